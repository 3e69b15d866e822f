"""Built-in skills; each module registers through the `drapecell` entry-point group."""
