"""The live view in Foxglove (--foxglove): the scene and the records (pure), the Foxglove
server and its channels, and the node (docs/foxglove.md)."""
