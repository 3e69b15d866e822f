"""The cobot driver: protocol node (node.py), command acceptance (acceptance.py), backends (sim.py)."""
