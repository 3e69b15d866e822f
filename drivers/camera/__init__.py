"""The camera driver: protocol node (node.py) and the ray-casting sim backend (sim.py)."""
