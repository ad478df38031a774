"""Stage 2: MJCF compiler, vehicle dynamics, contacts, lidar."""
