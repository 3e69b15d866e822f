"""An example mould-aware Cartesian skill for drapecell: trace an edge at a standoff."""
