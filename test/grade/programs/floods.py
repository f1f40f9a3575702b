"""Faulty: hammers the endpoint from many threads as fast as it can, never drives (fails
every case). Errors (429s, refused connections) are ignored: it just keeps going."""

from __future__ import annotations

import http.client
import threading

from ros_shim import HOST, PORT, rospy

THREADS = 16
PATHS = ('/time', '/request', '/AGVxPosition', '/AGVxVelocity?std_msgs/Float64=0.0')


def hammer(k: int) -> None:
    n, conn = 0, None
    while True:
        path = PATHS[n % len(PATHS)]
        n += 1
        try:                     # one kept-alive connection per thread: the most requests
            if conn is None:
                conn = http.client.HTTPConnection(HOST, PORT, timeout=2)
            conn.request('POST' if '?' in path else 'GET', path)
            conn.getresponse().read()
        except Exception:        # a flood does not care (429s, resets): connect again
            conn = None


if __name__ == '__main__':
    rospy.init_node('floods')
    print(f'flooding from {THREADS} threads', flush=True)
    threads = [threading.Thread(target=hammer, args=(k,), daemon=True) for k in range(THREADS)]
    for t in threads:
        t.start()
    threading.Event().wait()
