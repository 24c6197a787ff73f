"""Graph description, one-process and multi-process runners, launch files, rosbag2 recorder and report for balancebot."""
