"""Tracking metrics, time series of a run, odometry drift, summaries and figures."""
