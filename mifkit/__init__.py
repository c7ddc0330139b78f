"""mifkit: a plugin-based toolkit for online pedestrian tracking-by-detection (MIF).

Importing the package has no side effects: plugins are discovered only when a registry is built.
"""

__version__ = "0.1.0"
