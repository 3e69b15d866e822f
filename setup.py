"""The top-level folders become subpackages of one `drapecell` namespace.

pyproject.toml cannot prefix discovered packages, so the mapping is computed here; it keeps
`pip install .` and `pip install -e .` identical (both import `drapecell.core`, never `core`).
"""

from setuptools import find_packages, setup

FOLDERS = {"core": "drapecell.core", "skills": "drapecell.skills", "plugins": "drapecell.plugins", "drivers": "drapecell.drivers"}
# the public surfaces live in core/ but are imported by their own names (``drapecell.api``, ``drapecell.testing``)
PUBLIC = {"core/api": "drapecell.api", "core/testing": "drapecell.testing"}

packages: list[str] = []
package_dir: dict[str, str] = {}
for folder, name in FOLDERS.items():
    package_dir[name] = folder
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder) if f"{folder}/{sub}" not in PUBLIC]
for folder, name in PUBLIC.items():
    package_dir[name] = folder
    packages.append(name)

setup(packages=packages, package_dir=package_dir)
