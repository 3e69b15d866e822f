"""A new tool kind for drapecell, from outside it: a narrow spatula for sharp inside corners.

The built-in rules give a sharp inside edge to the person (no roller reaches the bottom of a
corner without a fillet). This package registers the spatula tool (its own contact geometry and
stiffness), a feature planner for its kind, and the ``rules+spatula`` selector, so ``auto_drape``
drapes such a corner with it — with no change to drapecell.
"""
