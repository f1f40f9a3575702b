"""The system as a whole: its one description, its one composition, and the runners that
bring it up (in one process, one process per node, or with no ROS at all)."""
