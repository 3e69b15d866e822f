pytest_plugins = ["drapecell.testing"]
