"""Runs as ROS 2 bags (rosbag2, MCAP storage) and ``ncsm replay``: the estimator and controller on a logged run.

``writer`` writes a run while it goes (``run_with_bag``); ``replay`` reads a bag (ours, or a real robot's
with the same topics) and runs the controller on it. Message types: ``messages``. Topics and frames:
docs/bag.md.
"""
