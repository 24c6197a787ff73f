"""Graph description, runners, launch files, rosbag2 recorder and report.

One graph description serves the one-process and multi-process runners and the launch files.
"""
