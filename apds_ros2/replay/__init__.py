"""A run read back from its rosbag2 (MCAP) bag, with no ROS: the bag opened and checked
(``bag``), the simulator's record checked against the streams it recorded (``check``), one run
per bag (``runs``). ``./apds report BAG...`` (tools/report_bags.py) builds the report from it;
docs/report-from-bags.md has what is read, what is checked and every refusal."""
