"""Configuration round trips: what is written repeats what was run."""

from __future__ import annotations

import dataclasses

import twinrotor as tr
from twinrotor.config import from_dict, load_config


def test_written_config_reads_back_equal(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        "[model]\npreset = \"paper-as-printed\"\n[model.parameters]\nk_um = 8.0\n"
        "[simulation]\nduration = 3.0\ndt = 0.002\nsubsteps = 2\n"
        "[controller]\nkind = \"cascade\"\nkp_e = [9.0, 5.0]\n"
        "[controller.parameters]\nC_Tm_pos = 1.4e-5\n"
        "[reference]\nkind = \"step\"\npsi_end = 0.3\npsi_time = 1.0\n"
        "[sensors]\nnoise_psi = 1e-3\n[actuators]\ndelay = 0.004\n"
    )
    cfg = load_config(path)
    again = tmp_path / "again.toml"
    again.write_text(cfg.to_toml())
    assert load_config(again) == cfg
    assert cfg.params.k_um == 8.0 and cfg.params.l_T1_sign == -1.0
    assert cfg.controller.params.C_Tm_pos == 1.4e-5 and cfg.controller.params.l_T1_sign == 1.0
    assert cfg.options.delay_steps == 2


def test_objects_changed_in_python_are_written_as_they_are():
    cfg = tr.SimulationConfig()
    reference = tr.MultisineReference(0.1, 0.2, ((0.1, 0.5, 0.3),), ())
    changed = dataclasses.replace(
        cfg, reference=reference, params=cfg.params.with_overrides(k_um=8.0), duration=2.0
    )
    # a later keyword override re-validates through the tables; nothing may revert
    again = changed.replace(dt=0.002)
    assert again.reference == reference
    assert again.params.k_um == 8.0
    assert (again.duration, again.dt) == (2.0, 0.002)
    assert from_dict(changed.to_dict()).controller == changed.controller
