"""Dataset collection: presets, the LeRobot writer, the node-transition file."""
