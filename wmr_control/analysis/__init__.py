"""Tracking metrics, time series of a run, odometry drift, summaries and figures."""

SETTLE_S = 2.0  # s: the "settled" metrics leave out this much of the start (the carrot's 1 s
# start ramp and the transient after it); here, so the command line shows it without numpy
