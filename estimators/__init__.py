"""Estimators that augment the INS error state with the flexure coefficients: an error-state
Kalman filter with RTS smoothing and a GTSAM factor-graph smoother.
"""
