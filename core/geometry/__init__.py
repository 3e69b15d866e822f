"""Mould geometry: loading meshes, extracting draping features, and the example moulds.

Modules are imported on demand (``from drapecell.core.geometry.features import ...``) so that
importing the package does not pull in open3d or matplotlib.
"""
