"""The robot model: the Panda and its planar chain, the impact map eq. (2)-(4), the traced
parameters (jm.Params), scenarios, model uncertainty, MuJoCo scenes.
"""
