"""The TurtleBot3 over ROS 2 (DDS, no ROS install needed): wire types, the adapter system, the emulator, bags."""
