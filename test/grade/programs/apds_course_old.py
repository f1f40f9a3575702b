"""The course APDS through the older ros_shim API: ``rospy.publisher``/``rospy.subscriber``,
plain type names, raw values (dicts json.dumps-ed by the program), 50 ms polls."""

from __future__ import annotations

from apds_course import CourseApds, main
from ros_shim import rospy


class OldStyleApds(CourseApds):
    def connect(self) -> None:
        for topic, attr in (('/AGVxPosition', 'x'), ('/AGVyPosition', 'y'),
                            ('/AGVanglePosition', 'theta'), ('/displacement', 'e')):
            rospy.subscriber(topic, 'Float64', self.setter(attr))
        rospy.subscriber('/request', 'List', self.on_queue)
        rospy.subscriber('/algorithm', 'String', self.on_algorithm)
        rospy.subscriber('/time', 'Float64', self.on_time)
        for topic in ('/AGVxVelocity', '/AGVyVelocity', '/AGVangularVelocity'):
            self.pub[topic] = rospy.publisher(topic, 'Float64')
        for topic in ('/pickup', '/delivered'):
            self.pub[topic] = rospy.publisher(topic, 'Dictionary')


if __name__ == '__main__':
    main(OldStyleApds())
