"""Built-in motion stages."""

from mifkit.plugins import hookimpl

from .kalman import KalmanMotion


@hookimpl
def register_stages():
    return [KalmanMotion]
