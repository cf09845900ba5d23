"""cascade-robust's settings grouped by stage: the sub-tables of its ``[controller]`` table.

The design (``CascadeRobustController``) keeps one flat field per setting; a config file
writes them under the stage they tune, next to the paper's gains::

    [controller]
    kind = "cascade-robust"
    kp_e = [10.5, 6.2]

    [controller.observers]
    observer_time = [0.5, 0.2]

    [controller.predictive]
    horizon = 3.0

A setting written directly under ``[controller]``, as earlier configs did, still loads;
:func:`flatten` returns a message for it that names its sub-table (the config loader warns
with it). The stages are described in ``twinrotor.control.cascade_robust``.
"""

from __future__ import annotations

import re
from typing import Any

KIND = "cascade-robust"

#: sub-table -> the design's fields it holds
STAGES: dict[str, tuple[str, ...]] = {
    "observers": ("observer_time", "observer_ramp", "torque_limit", "rotor_observer_time",
                  "rotor_limit"),
    "outer_loop": ("error_limit", "feedforward", "ki_m", "aw_gain", "integral_limit",
                   "coulomb_band"),
    "reaction": ("reaction_feedforward", "reaction_limit", "reaction_zero", "zero_floor"),
    "predictive": ("horizon", "segment", "model_step", "error_every", "smooth_weight",
                   "iterations", "offset_gain", "supervise_after", "switch_error",
                   "saturation_hold", "fallback_error", "fit_gravity", "plan_latency"),
}
#: field -> its sub-table
STAGE_OF: dict[str, str] = {key: stage for stage, keys in STAGES.items() for key in keys}


def flatten(table: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """The ``[controller]`` table with its stage sub-tables merged in (the design's flat
    keys), and one message per stage whose settings were written flat, naming the
    sub-table they belong to. Raises ValueError naming a sub-table that is not a table, a
    key that is not a setting of its stage, or a setting given both ways."""
    flat = {k: v for k, v in table.items() if k not in STAGES}
    moved: dict[str, list[str]] = {}
    for key in flat:
        if key in STAGE_OF:
            moved.setdefault(STAGE_OF[key], []).append(key)
    for stage, keys in STAGES.items():
        if stage not in table:
            continue
        sub = table[stage]
        if not isinstance(sub, dict):
            raise ValueError(f"[controller.{stage}] must be a table, got {sub!r}")
        for key, value in sub.items():
            if key not in keys:
                raise ValueError(f"[controller.{stage}] {key} is not a setting of this stage "
                                 f"(its settings: {', '.join(keys)})")
            if key in flat:
                raise ValueError(f"[controller] {key} is given twice: directly and in "
                                 f"[controller.{stage}]; keep the one in [controller.{stage}]")
            flat[key] = value
    messages = [f"[controller] {', '.join(keys)}: write {'them' if len(keys) > 1 else 'it'} "
                f"under [controller.{stage}] (flat keys of cascade-robust are deprecated)"
                for stage, keys in moved.items()]
    return flat, messages


def group(table: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`flatten`: a design's flat table with each stage's settings in
    its sub-table (stages in their order, settings in the stage's order)."""
    out = {k: v for k, v in table.items() if k not in STAGE_OF}
    for stage, keys in STAGES.items():
        sub = {k: table[k] for k in keys if k in table}
        if sub:
            out[stage] = sub
    return out


def name_stage(message: str) -> str:
    """A ``[controller]`` error about one setting, with that setting's sub-table named:
    "[controller] horizon = -1.0: ..." -> "[controller.predictive] horizon = -1.0: ..."."""
    m = re.match(r"\[controller\](:? '?)(\w+)", message)
    if m is None or m.group(2) not in STAGE_OF:
        return message
    return f"[controller.{STAGE_OF[m.group(2)]}]" + message[len("[controller]"):]
