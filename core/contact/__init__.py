"""The contact-draping library: tool bodies and their mould distance (``collision``), the pressing
force model (``force``), coverage of features (``coverage``), strokes planned with contact and
collision checks and their execution (``strokes``), and the stamp's tile cover (``stamp_tiles``).

Plugins reach it through :mod:`drapecell.api`; these modules may move behind it.
"""
