"""Motion: geometry first, timing second (ARCHITECTURE section 5)."""
