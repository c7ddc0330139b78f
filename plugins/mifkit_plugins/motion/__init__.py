"""Built-in motion stages: the rows of the paper's Table 1 (ego, ecc, kalman, kalman_ecc, mi)."""

from mifkit.plugins import hookimpl

from .boxes import EccMotion, EgoMotion
from .kalman import KalmanEccMotion, KalmanMotion, MIMotion


@hookimpl
def register_stages():
    return [KalmanMotion, KalmanEccMotion, MIMotion, EccMotion, EgoMotion]
