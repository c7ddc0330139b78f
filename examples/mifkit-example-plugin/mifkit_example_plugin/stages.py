"""Entry-point module of the example plugin: the `register_stages` hook implementation.

mifkit imports this module (named by `[project.entry-points.mifkit] example = ...`) and calls
`register_stages()`; every class it returns must subclass one of the stage kind bases of
`mifkit.stages`, set a unique `name` and declare a `Params` dataclass.
"""

from __future__ import annotations

from mifkit.plugins import hookimpl
from mifkit_example_plugin.association import GreedyAssociation
from mifkit_example_plugin.blocking import RadiusBlocking
from mifkit_example_plugin.detector import MotionBlobDetector


@hookimpl
def register_stages():
    return [RadiusBlocking, GreedyAssociation, MotionBlobDetector]
