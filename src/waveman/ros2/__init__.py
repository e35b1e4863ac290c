"""WaveMan in the ROS 2 world: its topics over DDS with ROS 2's own type and topic names
(cyclonedds, no ROS install needed) and MCAP recordings with ROS 2 schemas (rosbags, mcap).
Optional: ``pip install 'waveman[ros2]'``."""
