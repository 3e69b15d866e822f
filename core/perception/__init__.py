"""Perception: ray-cast RGB-D simulation, stream alignment and point clouds, ArUco tool poses."""
