"""Fitting the model to a real rig: experiments, logs, the staged fit and its report.

``twinrotor.identify(logs) -> IdentificationResult``; the experiments are in
``identify.experiments``, the lumped coefficients and the rule back to Tables 1-5 in
``identify.lumps``.
"""

from twinrotor.identify.core import IdentificationResult, identify

__all__ = ["IdentificationResult", "identify"]
