"""Sizes of the bodies on the floor (robots/urdf/ and the walls), for physics, agents and the log's scene."""

ROBOT_RADIUS_M = 0.18
HARVESTER_RADIUS_M = 0.05
HARVESTER_HEIGHT_M = 0.1
WALL_THICKNESS_M = 0.05
WALL_HEIGHT_M = 0.3
