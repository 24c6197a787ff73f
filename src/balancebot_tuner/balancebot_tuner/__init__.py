"""Episode runner, metrics, evaluation/comparison CLIs and the Modified-Jaya learning-rate tuner (offline and as a ROS 2 node)."""
