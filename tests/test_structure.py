"""Structure selection (identify.structure): which structural terms a rig's logs call for.

The rigs are those of ``structure_rigs`` (the paper's model with some structural terms
on), their logs the identification experiments as a 4096-count rig with tacho noise
records them. The selection starts from the paper's lumps (the staged fit's job is
tested in test_identify.py), so what is tested here is the selection alone.
"""

from __future__ import annotations

import numpy as np
import pytest

import twinrotor as tr
from structure_rigs import TERM_VALUES, rig
from test_identify import record
from twinrotor.identify import structure
from twinrotor.identify.data import read_log
from twinrotor.identify.fit import BOUND
from twinrotor.identify.lumps import TERM_LUMPS, apply_lumps, lumps_of, term_lumps_of
from twinrotor.parameters import STRUCTURAL_TERMS
from twinrotor.simulation.batch import simulate_batch

EXPERIMENTS = ("pitch-swing", "pitch-thrust", "yaw", "coupled")
PAPER = tr.Parameters()


@pytest.fixture(scope="module")
def choices(tmp_path_factory):
    """The selection on the paper's own plant and on a rig with every term on."""
    out = {}
    for name in ("paper", "all_terms"):
        p = PAPER if name == "paper" else rig(name)
        folder = tmp_path_factory.mktemp(name)
        logs = [read_log(record(e, p, folder, 3)) for e in EXPERIMENTS]
        out[name] = (logs, structure.select_structure(logs, PAPER, ALL_TERMS))
    return out


ALL_TERMS = tuple(STRUCTURAL_TERMS)  # the default candidates and those offered only


def test_the_default_candidates_leave_out_the_terms_offered_only_when_named(choices) -> None:
    logs, _ = choices["all_terms"]
    assert "linear_reaction" in structure.OFFERED_ONLY
    assert set(structure.DEFAULT_CANDIDATES) == set(ALL_TERMS) - {"linear_reaction"}
    choice = structure.select_structure(logs, PAPER)
    assert "linear_reaction" not in choice.decisions
    assert "linear_reaction" not in choice.params.active_terms


def test_the_paper_plant_keeps_no_term(choices) -> None:
    _, choice = choices["paper"]
    assert choice.kept == ()
    assert choice.params.active_terms == ()
    for decision in choice.decisions.values():
        assert not decision.kept and decision.reason


def test_a_rig_with_other_forms_keeps_the_terms_its_logs_show(choices) -> None:
    _, choice = choices["all_terms"]
    truth = rig("all_terms")
    # the cable, gyroscopic, thrust-curve and reaction terms stand far above the noise;
    # the two friction laws at these sizes do not, and are not checked (docs/model.md,
    # "Selecting the terms")
    strong = ("cubic_cable", "asymmetric_cable", "gyroscopic", "linear_thrust",
              "linear_reaction")
    assert set(strong) <= set(choice.kept)
    for term in strong:
        d = choice.decisions[term]
        assert d.bic_change < -structure.MIN_GAIN and "BIC" in d.reason
        for entry, value in TERM_VALUES[term].items():
            assert getattr(choice.params, entry) == pytest.approx(value, rel=0.25), entry
    assert choice.params.C_c3 == pytest.approx(truth.C_c3, rel=0.05)
    assert choice.params.C_c2 == pytest.approx(truth.C_c2, rel=0.1)
    assert choice.params.C_Rm_lin == pytest.approx(truth.C_Rm_lin, rel=0.1)
    assert choice.params.k_gy == pytest.approx(truth.k_gy, rel=0.2)
    assert "kept" in choice.summary() and "cubic_cable" in choice.summary()


def test_without_the_complexity_penalty_the_paper_plant_would_keep_terms(choices, monkeypatch):
    """The penalty is what keeps noise out: with k ln n and the margin removed, the paper's
    own plant gains a spurious term."""
    logs, _ = choices["paper"]
    monkeypatch.setattr(structure, "_bic", lambda rss, n, k: n * np.log(rss / n))
    monkeypatch.setattr(structure, "MIN_GAIN", 0.0)
    assert structure.select_structure(logs, PAPER).kept != ()


def test_the_selected_model_holds_the_rig(choices) -> None:
    """The paper scenario, 20 s at 1 ms, on the all-terms rig: cascade-robust on the
    selected model holds it within 0.005 rad after 10 s; the paper's cascade on it misses
    by less than half of what it misses on the paper's model."""
    _, choice = choices["all_terms"]
    plant = rig("all_terms")

    def overrides(p: tr.Parameters) -> dict[str, float]:
        return {k: v for k, v in p.to_dict().items() if v != getattr(PAPER, k)}

    robust = tr.simulate({
        "simulation": {"duration": 20.0}, "model": {"parameters": overrides(plant)},
        "controller": {"kind": "cascade-robust",
                       "parameters": overrides(choice.params)}})
    late = robust.t >= 10.0
    for axis in ("psi", "phi"):
        assert np.max(np.abs(robust[axis] - robust[f"{axis}_ref"])[late]) < 0.005, axis
    b = simulate_batch({"simulation": {"duration": 20.0}}, params=[plant, plant],
                       controller_params=[choice.params, PAPER])
    assert np.all(b.ok)
    errors = b.metrics_frame()[["e_psi_max_settled", "e_phi_max_settled"]].to_numpy()
    assert np.all(errors[0] < 0.5 * errors[1]), errors


def test_term_lumps_round_trip_through_the_lump_rule() -> None:
    p = rig("all_terms")
    lumps = term_lumps_of(p)
    assert set(lumps) == set(TERM_LUMPS)
    back = apply_lumps(PAPER, lumps)
    for name, value in lumps.items():
        assert term_lumps_of(back)[name] == pytest.approx(value, rel=1e-12), name
    assert back.active_terms == p.active_terms


def test_corrected_coefficients_stay_in_the_staged_fits_range(choices) -> None:
    """The regression's corrections of the paper's coefficients are a first guess: from a
    base whose negative main thrust is 50x too large the correction wants about -98 %;
    the result keeps every lump within [base / BOUND, base * BOUND] (a zero or negative
    thrust coefficient used to end identify with a ParameterError)."""
    logs, _ = choices["paper"]
    base = PAPER.with_overrides(C_Tm_neg=50 * PAPER.C_Tm_neg)
    choice = structure.select_structure(logs, base)
    before, after = lumps_of(base), lumps_of(choice.params)
    assert after["t_m_neg"] < before["t_m_neg"] / 2  # it did correct the lump
    for name, value in after.items():
        if before[name] > 0:
            assert before[name] / BOUND * (1 - 1e-12) <= value <= before[name] * BOUND, name
    assert structure._within_fit_range(-3.0, 2.0) == pytest.approx(2.0 / BOUND)
    assert structure._within_fit_range(1e3, 2.0) == pytest.approx(2.0 * BOUND)
    assert structure._within_fit_range(-1.0, 0.0) == 0.0


def test_unknown_candidate_is_refused_by_name(choices) -> None:
    logs, _ = choices["paper"]
    with pytest.raises(ValueError, match="'cable'"):
        structure.select_structure(logs, PAPER, candidates=("cable",))


@pytest.mark.slow
def test_identify_keeps_the_staged_fit_when_no_term_is_kept(choices) -> None:
    """On the paper's own plant the selection keeps nothing, and identify's set is then the
    staged fit's, unchanged (the equation error's base corrections are not written)."""
    from twinrotor.identify import identify

    logs, _ = choices["paper"]
    plain, grown = identify(logs), identify(logs, structure=True)
    assert grown.structure.kept == ()
    assert grown.params.to_vector().tolist() == plain.params.to_vector().tolist()


@pytest.mark.slow
def test_identify_refits_with_the_kept_terms_and_uses_them_where_they_validate_better(
        choices) -> None:
    """On the all-terms rig the terms are kept, every stage fitted again with them, and
    the grown model validates better than the staged fit without them."""
    from twinrotor.identify import identify
    from twinrotor.identify.core import _merit

    logs, _ = choices["all_terms"]
    plain, grown = identify(logs), identify(logs, structure=ALL_TERMS)
    assert grown.structure.used and "used" in grown.structure.note
    assert set(grown.params.active_terms) == set(grown.structure.kept)
    assert _merit(grown.verdicts, grown.quality) < _merit(plain.verdicts, plain.quality)
    assert grown.params.C_c3 == pytest.approx(rig("all_terms").C_c3, rel=0.1)


def test_identify_terms_names_the_candidates_and_refuses_unknown_ones(tmp_path,
                                                                       capsys) -> None:
    from twinrotor.cli import main

    out = tmp_path / "id"
    base = ["identify", "--data", str(tmp_path / "none.csv"), "--out", str(out)]
    assert main([*base, "--structure", "--terms", "linear_reaction,cable"]) == 2
    assert "unknown term 'cable'" in capsys.readouterr().err
    assert main([*base, "--terms", "linear_reaction"]) == 2
    assert "give both" in capsys.readouterr().err
    assert not out.exists()
