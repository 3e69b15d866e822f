"""An example third-party drapecell plugin (see README, "Write your own skill")."""
