"""The simulated world and the robot's controller: Hunt-Crossley contact, the flexible-joint plant
eq. (1), reference-spreading trajectories and control, the closed loop (jm.simulate).
"""
