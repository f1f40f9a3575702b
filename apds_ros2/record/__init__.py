"""Recording a run as a rosbag2 (MCAP) bag: the recorded types' definitions and hashes
(definitions.py), the bag writer on its own thread (writer.py), the recorder node (node.py).
docs/recording.md has the format and the choices."""
