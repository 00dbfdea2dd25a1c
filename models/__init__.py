"""Physics and sensor models: units, rotations, flexure, vibration, closed forms, attitude.

No I/O and no estimators: everything here is a function of arrays.
"""
