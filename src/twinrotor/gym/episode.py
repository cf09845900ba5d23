"""What a reset draws: parameters, reference and initial state of one episode.

Shared by the single and the vector environment so that sub-environment i of a vector
env seeded ``s`` draws exactly what a single env seeded ``s + i`` draws. The draws are
made from the episode's generator in a fixed order: parameters (if randomised), then
the reference (if random), then the initial state (if not given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twinrotor._checks import STATE_NAMES, as_vector
from twinrotor.gym.config import REFERENCE_KINDS, EnvConfig
from twinrotor.parameters import Parameters, as_parameter_vector
from twinrotor.references import (
    ConstantReference,
    MultisineReference,
    PaperReference,
    Reference,
)
from twinrotor.sampling import sample_parameters

__all__ = ["RESET_OPTIONS", "Episode", "random_multisine", "sample_episode"]

RESET_OPTIONS = ("state", "reference", "params")


@dataclass(frozen=True)
class Episode:
    """The draws of one reset: initial state x0, reference, packed parameter vector."""

    x0: np.ndarray
    reference: Reference
    reference_label: str
    params: np.ndarray


def random_multisine(
    rng: np.random.Generator,
    band: tuple[tuple[float, float], tuple[float, float]],
    frequencies: tuple[float, float],
    max_terms: int = 3,
) -> MultisineReference:
    """Offset plus 1..max_terms sines per axis, inside ``band`` (rad) for all t.

    Per axis: n ~ U{1..max_terms}; total amplitude A ~ U(0.2, 1) x half the band, split by
    Dirichlet(1) weights; offset ~ U(lo + A, hi - A); frequencies log-uniform in
    ``frequencies`` (rad/s); phases U(0, 2 pi).
    """
    axes = []
    for lo, hi in band:
        n = int(rng.integers(1, max_terms + 1))
        total = 0.5 * (hi - lo) * rng.uniform(0.2, 1.0)
        amps = total * rng.dirichlet(np.ones(n))
        offset = rng.uniform(lo + total, hi - total)
        w = np.exp(rng.uniform(math.log(frequencies[0]), math.log(frequencies[1]), size=n))
        phases = rng.uniform(0.0, 2.0 * math.pi, size=n)
        sines = tuple(
            (float(a), float(f), float(ph)) for a, f, ph in zip(amps, w, phases, strict=True)
        )
        axes.append((float(offset), sines))
    return MultisineReference(
        psi_offset=axes[0][0], psi_sines=axes[0][1], phi_offset=axes[1][0], phi_sines=axes[1][1]
    )


def _reference(rng: np.random.Generator, cfg: EnvConfig, choice: Any) -> tuple[Reference, str]:
    if isinstance(choice, Reference):
        return choice, type(choice).__name__
    if choice == "random":
        mix = np.asarray(cfg.reference_mix, dtype=float)
        choice = REFERENCE_KINDS[int(rng.choice(3, p=mix / mix.sum()))]
    if choice == "paper":
        return PaperReference(), "paper"
    if choice == "constant":
        (p_lo, p_hi), (f_lo, f_hi) = cfg.reference_band
        return ConstantReference(rng.uniform(p_lo, p_hi), rng.uniform(f_lo, f_hi)), "constant"
    if choice == "multisine":
        return random_multisine(rng, cfg.reference_band, cfg.multisine_frequencies), "multisine"
    raise ValueError(
        f"reference must be 'random', one of {REFERENCE_KINDS} or a Reference, got {choice!r}"
    )


def sample_episode(
    rng: np.random.Generator, cfg: EnvConfig, options: dict[str, Any] | None = None
) -> Episode:
    """Draw one episode; ``options`` may fix ``state``, ``reference`` and ``params``.

    ``options["state"]``: initial state (6 floats, inside the stops); ``"reference"``: a
    family name, ``"random"`` or a Reference; ``"params"``: a Parameters, preset name or
    packed vector used as is (no domain randomisation this episode).
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS) - {"reset_mask"})
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; known: {', '.join(RESET_OPTIONS)}")
    if options.get("params") is not None:
        params = as_parameter_vector(options["params"]).copy()
    elif cfg.randomize_params:
        params = sample_parameters(
            rng, cfg.nominal, cfg.param_spread, cfg.param_distribution
        ).to_vector()
    else:
        params = cfg.nominal.to_vector()
    reference, label = _reference(rng, cfg, options.get("reference", cfg.reference))
    if options.get("state") is not None:
        x0 = as_vector(options["state"], STATE_NAMES, "options['state']").copy()
        _check_inside_stops(x0, cfg.nominal)
    else:
        x0 = _random_state(rng, cfg)
    return Episode(x0=x0, reference=reference, reference_label=label, params=params)


def _random_state(rng: np.random.Generator, cfg: EnvConfig) -> np.ndarray:
    spread = np.asarray(cfg.init_spread, dtype=float)
    x0 = rng.uniform(-1.0, 1.0, size=6) * spread
    p = cfg.nominal
    x0[0] = min(max(x0[0], p.psi_min), p.psi_max)
    x0[1] = min(max(x0[1], p.phi_min), p.phi_max)
    return x0


def _check_inside_stops(x0: np.ndarray, p: Parameters) -> None:
    if not (p.psi_min <= x0[0] <= p.psi_max and p.phi_min <= x0[1] <= p.phi_max):
        raise ValueError(
            f"options['state'] must lie inside the stops psi in [{p.psi_min}, {p.psi_max}], "
            f"phi in [{p.phi_min}, {p.phi_max}] rad, got psi={x0[0]!r}, phi={x0[1]!r}"
        )
