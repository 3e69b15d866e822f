"""Safety: speed and separation monitoring (ISO/TS 15066), person detection, zone logic.

Monitoring software inside the cell's control system — not a certified safety function.
"""
