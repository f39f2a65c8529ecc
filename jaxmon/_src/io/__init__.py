"""Inputs and outputs: robot logs (jaxmon, libfranka CSV, franka_ros bags), result tables, plots.
"""
