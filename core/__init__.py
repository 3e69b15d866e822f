"""drapecell.core: the framework and the domain libraries (never imports skills, plugins or drivers)."""
