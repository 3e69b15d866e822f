"""Driver processes and their backends; they speak only the wire protocol (core.messages, core.bus)."""
