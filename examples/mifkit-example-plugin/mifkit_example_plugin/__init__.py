"""An example third-party mifkit plugin.

It provides three stages, registered through the `mifkit` entry-point group (see pyproject.toml):

  blocking/radius    - a detection is a candidate of a track when their centres are close
  association/greedy - greedy one-to-one matching by IoU, optionally gated by the motion distance
  detector/motion_blobs - moving blobs of a static camera: the template for wrapping your own model

Importing this package registers nothing by itself; mifkit loads `mifkit_example_plugin.stages`
when it builds its registry.
"""

__version__ = "0.1.0"
