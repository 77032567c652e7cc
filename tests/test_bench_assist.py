"""The assist-step benchmark (daemon.bench.assist): the step with the compiled TTC agrees with the
readable one, the checker catches a disagreement, and run(quick=True) has the expected shape.

No timing is asserted anywhere: benchmarks are not tests.
"""

import dataclasses
import math

import numpy as np
import pytest

from daemon.assist import ProposedAssist, ttc_numba
from daemon.bench import assist as bench
from daemon.bench.result import Section
from daemon.config import load
import scenes

DT = 0.025
CONFIG = load(None)


def wall_ahead(distance):
    return scenes.scene(scenes.segment(distance, -2.0, distance, 2.0))


def touching():
    """A point inside the configured footprint (|x| <= 0.225, |y| <= 0.19): TTC 0."""
    return np.array([[0.1, 0.05], [2.0, 0.0]])


# A hand-made sequence of scans (points, v_res, omega_res, dt) through every case.  With the
# defaults (T_th = 10 s, hysteresis 0.1):
HAND_SEQUENCE = (
    [(scenes.open_space(), 0.4, 0.0, 0.0)] * 2  # nothing seen: Case 0, no force
    + [(wall_ahead(5.0), 0.45, 0.0, DT)]  # TTC 11.1 s > T_th: still Case 0
    + [(scenes.block_ahead_right(0.5), 0.4, 0.0, DT)] * 4  # blocked ahead, free left: Case 1
    + [(scenes.block_ahead_right(0.5), 0.4, 0.3, DT)]  # the same on an arc
    + [(scenes.dead_end(), 0.3, 0.0, DT)] * 4  # every arc blocked: Case 2
    + [(scenes.dead_end(), 0.3, -0.2, 0.1)]  # ... turning right, longer dt
    + [(wall_ahead(4.8), 0.45, 0.0, DT)] * 2  # TTC 10.2 s: held by the hysteresis
    + [(scenes.open_space(), 0.4, 0.0, DT)] * 3  # back to Case 0, force decays
    + [(scenes.block_ahead_right(0.5), 0.0, 0.0, DT)]  # stopped: TTC inf, Case 0
    + [(scenes.block_ahead_right(0.5), -0.2, 0.1, DT)]  # reversing: TTC inf, Case 0
    + [(touching(), 0.2, 0.0, DT)] * 2  # touching: TTC 0, Case 2
    + [(scenes.block_ahead_right(0.5), 0.4, 0.005, DT)]  # |omega| < Omega_th: straight
)

VARIANTS = {
    "configured": {},
    "paper footprint": {"length": 0.0, "f_max": math.inf},
    "saturated": {"f_max": 0.3},
    "N=11": {"N": 11},
    "N=81 (array form)": {"N": 81},
}


def law_kwargs(variant, **changes):
    return bench.assist_kwargs(CONFIG, **{**VARIANTS[variant], **changes})


@pytest.fixture(scope="module")
def drives():
    """Seeded LRF scans in the course world and in the dead end (a Case 1 -> Case 2 approach)."""
    planned = bench.plan_drives(CONFIG, course_drives=1, dead_end_drives=1, steps=12, seed=3)
    return [bench.drive_scans(d, CONFIG.lrf) for d in planned]


def run_pair(reference, other, sequences):
    """Step both laws through every sequence; the (reference output, differences) per step."""
    out = []
    for seq in sequences:
        reference.reset()
        other.reset()
        for pts, v, w, dt in seq:
            ref = reference.step(pts, v, w, dt)
            out.append((ref, bench.compare_outputs(ref, other.step(pts, v, w, dt))))
    return out


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_the_compiled_step_agrees_with_the_readable_one(variant, drives):
    import numba  # noqa: F401  (a test dependency: without it this test errors, it does not skip)

    results = run_pair(
        ProposedAssist(**law_kwargs(variant, compiled=False)),
        ProposedAssist(**law_kwargs(variant, compiled=True)),
        [HAND_SEQUENCE, *drives],
    )
    # the sequences do visit every case (and the arcs are evaluated on most steps)
    assert {ref.case for ref, _ in results} == {0, 1, 2}
    bad = [(k, diffs) for k, (_, diffs) in enumerate(results) if diffs]
    assert bad == []


def test_the_hand_sequence_visits_the_cases_it_says():
    law = ProposedAssist(**law_kwargs("configured"))
    cases = [law.step(*scan).case for scan in HAND_SEQUENCE]
    assert cases[:3] == [0, 0, 0]
    assert cases[3:8] == [1] * 5
    assert cases[8:13] == [2] * 5
    assert cases[13:15] != [0, 0]  # TTC 10.2 s > T_th, but within the hysteresis band
    assert cases[15:20] == [0] * 5
    assert cases[20:22] == [2, 2]
    # the filter state carries over: after Case 2 the force decays instead of dropping to 0
    law.reset()
    outs = [law.step(*scan) for scan in HAND_SEQUENCE[:18]]
    assert outs[15].case == 0 and outs[15].f_v != 0.0 and abs(outs[17].f_v) < abs(outs[15].f_v)


def test_compare_outputs_flags_each_field_beyond_rtol():
    law = ProposedAssist(**law_kwargs("configured"))
    out = law.step(scenes.dead_end(), 0.3, 0.0, DT)
    assert out.case == 2
    assert bench.compare_outputs(out, out) == []
    # below rtol (1e-9) is agreement, above it is not
    assert bench.compare_outputs(out, dataclasses.replace(out, f_v=out.f_v * (1 + 1e-11))) == []
    assert bench.compare_outputs(out, dataclasses.replace(out, f_v=out.f_v * (1 + 1e-8)))[0].startswith("f_v")
    arc_ttc = out.arc_ttc.copy()
    arc_ttc[3] *= 1 + 1e-8
    assert bench.compare_outputs(out, dataclasses.replace(out, arc_ttc=arc_ttc)) == [
        f"arc_ttc[3] {float(arc_ttc[3])!r} != {float(out.arc_ttc[3])!r} (1 arcs)"
    ]
    assert bench.compare_outputs(out, dataclasses.replace(out, case=1, chosen=out.chosen + 1)) == [
        "case 1 != 2",
        f"chosen {out.chosen + 1} != {out.chosen}",
    ]
    # inf and nan compare equal to themselves, not to numbers
    assert bench.compare_outputs(out, dataclasses.replace(out, ttc=math.inf)) != []
    case0 = law.step(scenes.open_space(), 0.3, 0.0, DT)
    assert math.isnan(case0.v_avo) and bench.compare_outputs(case0, case0) == []


def test_the_interleaved_run_detects_a_perturbed_implementation(drives):
    kwargs = law_kwargs("configured")
    impls = [
        bench.Impl("readable", ProposedAssist(**kwargs), 1),
        bench.Impl("exact", ProposedAssist(**kwargs), 1),
        bench.Impl("perturbed", ProposedAssist(**{**kwargs, "K_omega": kwargs["K_omega"] * (1 + 1e-7)}), 1),
    ]
    result = bench.interleave(impls, [HAND_SEQUENCE, drives[0]], reps=1)
    dis = result["disagreements"]
    assert dis and all(d.startswith("perturbed vs readable") and "f_omega" in d for d in dis)
    # every step is timed once per implementation, and the case counts are the reference's
    steps = len(HAND_SEQUENCE) + len(drives[0])
    assert [len(im.times_ns) for im in impls] == [steps] * 3 and sum(result["cases"].values()) == steps
    section = Section("assist step")
    section.notes.append("an earlier note")
    bench.report_disagreements(section, dis)
    fig = section.figures[-1]
    assert fig.value == len(dis) and fig.met is False
    assert section.notes[0].startswith(f"DISAGREEMENT: {len(dis)} outputs differ")


def test_run_reports_a_disagreement_prominently(monkeypatch):
    """A compiled kernel that is off by 1e-7 (relative) in every TTC is reported first."""
    import numba  # noqa: F401  (a test dependency: without it this test errors, it does not skip)

    real = ttc_numba.arcs_time_to_collision
    monkeypatch.setattr(ttc_numba, "arcs_time_to_collision", lambda *a, **k: real(*a, **k) * (1 + 1e-7))
    section = bench.run(quick=True)
    fig = next(f for f in section.figures if f.name.startswith("disagreements"))
    assert fig.value > 0 and fig.met is False
    assert section.notes[0].startswith("DISAGREEMENT")


EXPECTED_FIGURES = [
    "readable step, median",
    "readable step, p99",
    "readable vs compiled TTC, median",
    "readable vs compiled TTC, p99",
    "scans that evaluated the arcs",
    "disagreements with ProposedAssist (rtol 1e-09)",
    "scaling: max relative residual of t = a + bM + cN + dNM",
    "largest size (M=4320, N=181), median",
]


def test_run_quick_has_the_expected_figures_with_finite_values():
    import numba  # noqa: F401  (a test dependency: without it this test errors, it does not skip)

    lines = []
    section = bench.run(quick=True, echo=lines.append)
    assert section.name == "assist step"
    assert [f.name for f in section.figures] == EXPECTED_FIGURES
    for f in section.figures:
        assert math.isfinite(f.value), f.name
        assert f.ref_value is None or math.isfinite(f.ref_value), f.name
        assert (f.goal is None) == (f.met is None), f.name
    by_name = {f.name: f for f in section.figures}
    assert by_name["disagreements with ProposedAssist (rtol 1e-09)"].value == 0
    assert by_name["largest size (M=4320, N=181), median"].ref_value == 25.0
    assert any(n.startswith("numba kernel compiled in") for n in section.notes)
    assert {(r["M"], r["N"]) for r in section.details["scaling"]} >= {(270, 11), (4320, 181)}
    assert lines and all(line.startswith("assist step:") for line in lines)
    section.to_dict()  # serialisable shape


def test_run_without_numba_says_the_compiled_kernel_was_not_measured(monkeypatch):
    monkeypatch.setattr(ttc_numba, "available", lambda: False)
    section = bench.run(quick=True)
    assert "numba not installed: compiled kernel not measured" in section.notes
    fig = next(f for f in section.figures if f.name == "readable vs compiled TTC, median")
    assert fig.met is None and math.isnan(fig.ref_value)
    assert "readable vs compiled TTC, p99" not in [f.name for f in section.figures]


def test_fit_linear_is_exact_on_linear_work_and_flags_quadratic_work():
    rows = [
        {"M": m, "N": n, "points": float(m), "median_ms": 0.1 + 1e-5 * m + 2e-6 * n * m}
        for m in (270, 1081, 4320)
        for n in (11, 21, 81, 181)
    ]
    fit = bench.fit_linear(rows)
    assert fit["bilinear"]["max_rel_residual"] < 1e-9 and fit["bilinear"]["r2"] == pytest.approx(1.0)
    assert fit["bilinear"]["coef_ms"][3] == pytest.approx(2e-6)
    quadratic = [{**r, "median_ms": 0.1 + 1e-10 * (r["N"] * r["M"]) ** 2} for r in rows]
    assert bench.fit_linear(quadratic)["bilinear"]["max_rel_residual"] > bench.LINEAR_GOAL


def test_drives_are_seeded_and_scans_are_what_the_node_sees():
    a = bench.plan_drives(CONFIG, 1, 1, 5, seed=7)
    b = bench.plan_drives(CONFIG, 1, 1, 5, seed=7)
    assert [d.poses for d in a] == [d.poses for d in b] and [d.velocities for d in a] == [d.velocities for d in b]
    assert [d.world.name for d in a] == ["course", "dead end"]
    scans = bench.drive_scans(a[0], CONFIG.lrf)
    again = bench.drive_scans(a[0], CONFIG.lrf)
    assert all(np.array_equal(p, q) for (p, *_), (q, *_) in zip(scans, again))
    assert [dt for *_, dt in scans] == [0.0] + [DT] * 4
    for pts, *_ in scans:
        assert pts.shape[1] == 2 and 0 < len(pts) <= 1081 and np.isfinite(pts).all()
    assert all(len(p) <= 270 for p, *_ in bench.drive_scans(a[0], CONFIG.lrf, beams=270))
