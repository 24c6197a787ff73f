"""Shared helpers of every balancebot ROS node process: the Jazzy main() idiom and spin loops."""
