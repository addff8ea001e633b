"""Sensing: the radiation field and its shielding, the robots' Poisson detectors and the live source estimates."""

from formplan.sensing.radiation import (DetectorSpec, Detectors, PointSource, RadiationError, RadiationField, Reading,
                                        check_readings, check_sources, field_from_spec)
from formplan.sensing.estimator import SHIELDING_NOTE, EstimatorSettings, SourceEstimate, SourceEstimator
from formplan.sensing.posterior import CredibleRegion, PosteriorSettings, SourcePosterior
from formplan.sensing.shielding import MATERIALS, MU_CONCRETE, MU_STEEL, Shielding, attenuation_coefficient

__all__ = [
    "CredibleRegion",
    "DetectorSpec",
    "Detectors",
    "EstimatorSettings",
    "MATERIALS",
    "MU_CONCRETE",
    "MU_STEEL",
    "PointSource",
    "PosteriorSettings",
    "RadiationError",
    "RadiationField",
    "Reading",
    "SHIELDING_NOTE",
    "Shielding",
    "SourceEstimate",
    "SourceEstimator",
    "SourcePosterior",
    "attenuation_coefficient",
    "check_readings",
    "check_sources",
    "field_from_spec",
]
