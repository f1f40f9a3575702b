"""Faulty: connects, then blocks forever doing nothing (fails every case)."""

from __future__ import annotations

import threading

from ros_shim import rospy

if __name__ == '__main__':
    rospy.init_node('hangs')
    print('connected; now blocking forever', flush=True)
    threading.Event().wait()
