"""Data: exact-kinematics simulation of gyro outputs, and atomic file output."""
