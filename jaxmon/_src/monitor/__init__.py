"""The monitor: momentum observer eq. (6)-(7), detector eq. (8)-(9), Algorithm 1 and its envelope
eq. (10)-(18), the online stages, tunings, the data-driven reference.
"""
