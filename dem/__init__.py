"""segcal DEM engine (Warp): spheres and multi-sphere clumps, Hertz-Mindlin (no slip)
with tangential history, rolling friction type C, moving walls, many worlds per launch.

Units are SI throughout (m, kg, s, Pa). Gravity and all vectors are in the world frame;
z is up unless a scene says otherwise.
"""
