"""The corpus scorer (tests/refsim/score.py, benchmarks/bench_discovery.py) on hand-made diagnosis JSON.

Each rule of the scorer is pinned by a case that flips when the rule is changed: the equivalents,
the "n/a" of a labkit without ``unexplained``, the top-share entry, the half-overlap of a time
region, the leave-one-out's bad files, the targets' aggregation.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from refsim import score as S

ROOT = Path(__file__).resolve().parents[1]
TIME = {"pattern": "time", "from": 8.0, "to": 14.0}
AT = {"layout": "speed", "sample_time": 0.01, "motor": "dd12v", "axis": "rotary"}
OUT_A = dict(AT, effects=[], kind="outside_a", outside=True, where=[TIME])
OUT_B = dict(AT, effects=[], kind="outside_b", outside=True, where=[{"pattern": "speed"}, {"pattern": "speed_squared"}])
NONE = dict(AT, effects=[], kind="none", outside=False, where=[])
LOAD = dict(AT, effects=["load_torque"], kind="load_torque", outside=False, where=[])
DELAY = dict(AT, effects=["delay"], kind="delay", outside=False, where=[])


def js(chain=(), verdict=None, equivalents=None, unexplained="absent"):
    out = {"baseline": {}, "candidates": [], "verdict": verdict or (chain[0] if chain else "none"),
           "chain": [{"effect": c} for c in chain], "equivalents": equivalents or {}}
    if unexplained != "absent":
        out["unexplained"] = unexplained
    return out


def unexp(*where, ratio=13.0):
    return {"ratio": ratio, "where": list(where)}


def test_effect_set_and_the_unexplained_verdict_names_no_effect():
    assert S.effect_set(js(["delay", "stiction"])) == {"delay", "stiction"}
    assert S.effect_set({"verdict": "unexplained"}) == set() == S.effect_set({"verdict": "none"})
    assert S.effect_set({"verdict": "deadzone"}) == {"deadzone"}


def test_right_set_counts_a_declared_equivalent_and_nothing_else():
    eq = {"asymmetric_friction": ["load_torque"]}
    assert S.right_set(js(["asymmetric_friction"], equivalents=eq), ["load_torque"])
    assert not S.right_set(js(["asymmetric_friction"], equivalents=eq), ["load_torque"], equivalents=False)
    assert not S.right_set(js(["asymmetric_friction"]), ["load_torque"])            # not declared: wrong
    assert not S.right_set(js(["asymmetric_friction", "delay"], equivalents=eq), ["load_torque"])  # superset
    assert not S.right_set(js([]), ["delay"]) and S.right_set(js([]), [])
    # one chain effect stands for one true effect: two true effects need two chain effects
    eq2 = {"asymmetric_friction": ["load_torque", "stiction"]}
    assert not S.right_set(js(["asymmetric_friction"], equivalents=eq2), ["load_torque", "stiction"])
    assert S.right_set(js(["asymmetric_friction", "delay"], equivalents=eq2), ["delay", "stiction"])
    # two chain effects standing for the same true one are a superset, not the set
    assert not S.right_set(js(["asymmetric_friction", "load_torque"], equivalents=eq), ["load_torque"])


def test_overlap_of_intervals():
    assert S.overlap(0.0, 1.0, 2.0, 3.0) == 0.0 == S.overlap(2.0, 3.0, 0.0, 1.0)
    assert S.overlap(0.0, 2.0, 1.0, 3.0) == 1.0 == S.overlap(3.0, 1.0, 2.0, 0.0)


def test_unexplained_absent_is_na_null_is_none_an_object_is_set():
    assert S.unexplained_state(js()) == S.NA
    assert S.unexplained_state(js(unexplained=None)) is None
    u = unexp(TIME)
    assert S.unexplained_state(js(unexplained=u)) == u
    row = S.score(js(), OUT_A)
    assert row["unexplained"] == S.NA and row["points_at"] == S.NA
    assert S.share([row], "unexplained") == (None, 1)
    assert S.fmt_share(S.share([row], "unexplained")) == "n/a (of 1)"


def test_points_at_takes_the_top_share_entry():
    good = dict(TIME, share=0.6)
    other = {"pattern": "speed", "share": 0.3}
    assert S.points_at(unexp(other, good), OUT_A["where"])            # the top entry, not the first
    assert not S.points_at(unexp(dict(good, share=0.2), other), OUT_A["where"])
    assert S.top_where(unexp(dict(other, share=0.5), dict(good, share=0.5)))["pattern"] == "speed"  # ties: first
    assert not S.points_at(unexp(), OUT_A["where"]) and not S.points_at(None, OUT_A["where"])
    assert S.points_at(unexp({"pattern": "speed_squared", "share": 1.0}), OUT_B["where"])
    assert not S.points_at(unexp({"pattern": "voltage", "share": 1.0}), OUT_B["where"])


@pytest.mark.parametrize("interval, ok", [
    ((8.0, 14.0), True),
    ((11.0, 14.0), True),          # half of the true 6 s, and all of its own 3 s
    ((11.01, 14.0), False),        # just under half of the true interval
    ((5.0, 11.0), True),           # 3 s of 6 s each way
    ((5.0, 10.99), False),
    ((8.0, 20.0), True),           # 6 s of its 12 s: half of the longer
    ((8.0, 20.1), False),          # a region much longer than the truth does not point at it
    ((0.0, 40.0), False),
    ((14.0, 20.0), False),         # touching is no overlap
    ((14.0, 8.0), True),           # from/to in either order
])
def test_a_time_region_overlaps_the_true_one_by_half_of_the_longer(interval, ok):
    f, t = interval
    assert S.points_at(unexp({"pattern": "time", "share": 0.8, "from": f, "to": t}), OUT_A["where"]) is ok


def test_a_time_entry_without_a_finite_interval_does_not_point():
    assert not S.points_at(unexp({"pattern": "time", "share": 0.8}), OUT_A["where"])
    assert not S.points_at(unexp({"pattern": "time", "share": 0.8, "from": None, "to": 12.0}), OUT_A["where"])


def test_leave_one_out_candidates_and_the_bad_files():
    cat = ["stiction", "load_torque", "asymmetric_friction", "delay"]
    assert S.loo_candidates("load_torque", cat) == ["stiction", "delay"]      # the equivalent goes too
    assert S.loo_candidates("delay", cat) == ["stiction", "load_torque", "asymmetric_friction"]
    # a false none with null, a wrong name with null: bad; a wrong name with unexplained set: not bad
    assert S.score(js([], unexplained=None), DELAY, loo="delay")["bad"] is True
    assert S.score(js(["encoder_quantization"], unexplained=None), DELAY, loo="delay")["bad"] is True
    assert S.score(js(["encoder_quantization"], unexplained=unexp()), DELAY, loo="delay")["bad"] is False
    assert S.score(js([], verdict="unexplained", unexplained=unexp()), DELAY, loo="delay")["bad"] is False
    # a verdict inside the class (the equivalent was a candidate after all) is not outside it
    assert S.score(js(["asymmetric_friction"], unexplained=None), LOAD, loo="load_torque")["bad"] is False
    assert S.score(js([]), DELAY, loo="delay")["bad"] == S.NA
    rows = [dict(S.score(js([], unexplained=None), DELAY, loo="delay"), left_out="delay"),
            dict(S.score(js([], verdict="unexplained", unexplained=unexp()), DELAY, loo="delay"), left_out="delay")]
    per = S.loo_summary(rows)
    assert per["delay"]["set"] == (1, 2) and per["delay"]["bad"] == (1, 2)
    assert per["delay"]["verdicts"] == {"none": 1, "unexplained": 1}


def test_summary_counts_each_target_over_its_own_files():
    rows = [S.score(js(["delay"], unexplained=None), DELAY),                    # right, null
            S.score(js(["stiction"], unexplained=unexp()), DELAY),              # wrong, set
            S.score(js([], unexplained=None), NONE),                            # right, null: good
            S.score(js([], verdict="unexplained", unexplained=unexp()), NONE),  # right set, but not null
            S.score(js([], verdict="unexplained", unexplained=unexp(dict(TIME, share=0.7))), OUT_A),
            S.score(js(["delay"], unexplained=unexp({"pattern": "time", "share": 0.9, "from": 0, "to": 3})), OUT_A),
            S.score(js([], unexplained=None), OUT_B),                           # a false "none"
            S.score(None, DELAY, error="exit 2: bad file")]                     # a refusal is a miss
    s = S.summary(rows)
    assert s["right"] == (3, 5) and s["strict"] == (3, 5)
    assert s["none_null"] == (1, 2)
    assert s["outside_set"] == (2, 3) and s["outside_points_at"] == (1, 3)
    assert s["catalogue_unexplained_set"] == (1, 3)
    assert S.fmt_share(s["right"], 0.95) == "3/5 = 60 %  [target >= 95 %: NOT met]"
    assert S.fmt_share((19, 20), 0.95) == "19/20 = 95 %  [target >= 95 %: met]"
    assert S.grouped(rows[:2], lambda r: r["kind"], "right") == {"delay": (1, 2)}


def _bench():
    spec = importlib.util.spec_from_file_location("bench_discovery", ROOT / "benchmarks" / "bench_discovery.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_discovery", mod)
    spec.loader.exec_module(mod)
    return mod


def test_bench_filters_and_the_leave_one_out_plan():
    b = _bench()
    truth = {"delay__speed__10ms__dd12v.csv": DELAY, "none__angle__50ms__dd12v.csv": NONE,
             "outside_a__speed__10ms__dd12v.csv": OUT_A, "load_torque__counts__50ms__gm6v100.csv": LOAD}
    assert b.select(truth, files="delay__*,none__*") == ["delay__speed__10ms__dd12v.csv", "none__angle__50ms__dd12v.csv"]
    assert b.select(truth, effects="outside_a,load_torque") == ["load_torque__counts__50ms__gm6v100.csv",
                                                                  "outside_a__speed__10ms__dd12v.csv"]
    assert b.select(truth, only="50ms", limit=1) == ["load_torque__counts__50ms__gm6v100.csv"]
    plan = b.loo_plan(truth, sorted(truth))
    assert [(f.split("__")[0], e) for f, e, _ in plan] == [("delay", "delay"), ("load_torque", "load_torque")]
    assert all(e not in c for _, e, c in plan) and "asymmetric_friction" not in plan[1][2]


def test_bench_caches_each_diagnosis_and_reads_it_back(tmp_path, monkeypatch):
    b = _bench()
    calls = []

    def fake(path, candidates=None, use_subprocess=False):
        calls.append(path)
        return js(["delay"], unexplained=None), None

    monkeypatch.setattr(b, "diagnose_json", fake)
    csv = tmp_path / "delay__speed__10ms__dd12v.csv"
    csv.write_text("t,u,omega\n")
    job = {"file": csv.name, "path": str(csv), "entry": DELAY, "mode": "full", "left_out": None,
           "candidates": None, "sha256": b._sha256(csv), "cache": str(tmp_path / "c" / "full" / "x.json")}
    first = b.run_all([job], 1)
    again = b.run_all([job], 1)
    assert len(calls) == 1 and not first[0]["cached"] and again[0]["cached"]
    assert again[0]["js"] == first[0]["js"]
    # a changed file is diagnosed again
    csv.write_text("t,u,omega\n0,0,0\n")
    b.run_all([dict(job, sha256=b._sha256(csv))], 1)
    assert len(calls) == 2
    text, data = b.report(again, {csv.name: DELAY})
    assert "right effect set" in text and data["summary"]["right"] == (1, 1)
    assert "no-effect files, unexplained null: 0/0" in text


def test_bench_report_says_n_a_without_unexplained_and_marks_a_held_out_corpus(tmp_path, capsys):
    b = _bench()
    res = [{"file": "o.csv", "js": js([]), "entry": OUT_A, "error": None, "seconds": 1.0}]
    text, _ = b.report(res, {"o.csv": OUT_A})
    assert "out-of-catalogue files, unexplained set: n/a (of 1)" in text
    truth = {"o.csv": dict(OUT_A, held_out=True)}
    b._held_out_check(tmp_path, truth, ["o.csv"], "rev1")
    assert "WARNING" not in capsys.readouterr().out
    b._held_out_check(tmp_path, truth, ["o.csv"], "rev2")
    out = capsys.readouterr().out
    assert "WARNING" in out and "rev1" in out
    assert len((tmp_path / b.HELD_OUT_MARK).read_text().splitlines()) == 2


def test_bench_report_with_unexplained_present():
    b = _bench()
    good = js([], verdict="unexplained", unexplained=unexp(dict(TIME, share=0.8), {"pattern": "speed", "share": 0.2}))
    res = [{"file": "a.csv", "js": good, "entry": OUT_A, "error": None, "seconds": 1.0},
           {"file": "b.csv", "js": js([], unexplained=None), "entry": OUT_B, "error": None, "seconds": 1.0},
           {"file": "n.csv", "js": js([], unexplained=None), "entry": NONE, "error": None, "seconds": 1.0}]
    text, data = b.report(res, {"a.csv": OUT_A, "b.csv": OUT_B, "n.csv": NONE})
    assert "out-of-catalogue files, unexplained set: 1/2 = 50 %  [target >= 90 %: NOT met]" in text
    assert "where points at the truth: 1/2 = 50 %" in text
    assert "no-effect files, unexplained null: 1/1 = 100 %  [target >= 95 %: met]" in text
    loo = [{"file": "d.csv", "js": js(["stiction"], unexplained=None), "entry": DELAY, "error": None,
            "seconds": 2.0, "left_out": "delay"}]
    text, data = b.report_loo(loo)
    assert "bad (verdict outside the class with unexplained null): 1/1  [target 0: NOT met]" in text
    assert data["leave_one_out"]["delay"]["verdicts"] == {"stiction": 1}
