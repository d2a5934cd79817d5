import numpy as np
import pytest
from signals import synthetic

from manilong_ms.decompose import (
    Phase,
    PhaseError,
    RuleConfig,
    boundary_scores,
    decompose_rules,
    events_from_phases,
    macro_steps,
    validate_phases,
)


def stages(result):
    return [p.stage for p in result.phases]


def test_rules_find_each_cycle_and_its_boundaries():
    cmd, op, qv, true = synthetic([(20, 5, 30), (15, 4, 25)])
    result = decompose_rules(cmd, op, qv)
    assert stages(result) == ["pre-contact", "grasping", "post-contact"] * 2
    assert result.phases[0].start == 0 and result.phases[-1].end == len(op) - 1
    assert result.phases[1].start == 21, "pre-contact ends when the arm comes to rest"
    assert boundary_scores(result.events, true, tolerance=1) == pytest.approx(
        dict(precision=1.0, recall=1.0, matched=4, predicted=4, true=4, tolerance=1)
    )


def test_rules_are_robust_to_sensor_noise():
    cmd, op, qv, true = synthetic([(20, 5, 30), (15, 6, 25), (18, 5, 20)], noise=1.0, seed=3)
    result = decompose_rules(cmd, op, qv, RuleConfig(smooth_window=3))
    assert len(result.phases) == 9
    scores = boundary_scores(result.events, true, tolerance=2)
    assert scores["precision"] == 1.0 and scores["recall"] == 1.0


def test_a_regrasp_is_its_own_cycle():
    cmd, op, qv, true = synthetic([(20, 5, 30), (0, 1, 25)])  # reopens and closes again without moving
    result = decompose_rules(cmd, op, qv)
    assert stages(result) == ["pre-contact", "grasping", "post-contact"] * 2
    assert boundary_scores(result.events, true, tolerance=2)["recall"] == 1.0


def test_a_demo_that_ends_while_holding():
    cmd, op, qv, true = synthetic([(20, 5, 30), (15, 5, 25)], end_holding=True)
    result = decompose_rules(cmd, op, qv)
    assert stages(result)[-1] == "post-contact" and result.phases[-1].end == len(op) - 1
    assert result.phases[-1].release is None
    assert [e["type"] for e in result.events] == ["grasp", "release", "grasp"]


def test_a_demo_without_a_grasp_is_one_pre_contact_phase():
    cmd = np.ones(30)
    result = decompose_rules(cmd, np.full(31, 0.08), np.zeros((31, 7)))
    assert stages(result) == ["pre-contact"] and result.events == []


def test_mismatched_signals_are_rejected():
    with pytest.raises(PhaseError, match="signals disagree"):
        decompose_rules(np.ones(10), np.ones(5), np.zeros((11, 7)))


@pytest.mark.parametrize(
    "phases,match",
    [
        ([], "non-empty"),
        ([{"stage": "grasping", "start": 0, "end": 9}], "order requires 'pre-contact'"),
        ([{"stage": "pre-contact", "start": 0, "end": 4}, {"stage": "grasping", "start": 6, "end": 9}], "contiguous"),
        ([{"stage": "pre-contact", "start": 0, "end": 7}], "must cover"),
        ([{"stage": "reaching", "start": 0, "end": 9}], "unknown stage"),
        ([{"stage": "pre-contact", "start": 5, "end": 2}], "after end"),
        ([{"stage": "pre-contact", "start": "a", "end": 9}], "integers"),
    ],
)
def test_validation_names_the_problem(phases, match):
    with pytest.raises(PhaseError, match=match):
        validate_phases(phases, n_frames=10)


def test_events_follow_from_phases():
    phases = validate_phases(
        [
            dict(stage=s, start=a, end=b)
            for s, a, b in [
                ("pre-contact", 0, 9),
                ("grasping", 10, 12),
                ("post-contact", 13, 30),
                ("pre-contact", 31, 40),
                ("grasping", 41, 42),
                ("post-contact", 43, 60),
            ]
        ],
        61,
    )
    assert events_from_phases(phases) == [
        dict(step=13, type="grasp"),
        dict(step=31, type="release"),
        dict(step=43, type="grasp"),
    ]


def test_scores_count_each_true_event_once():
    true = [dict(step=10, type="grasp"), dict(step=50, type="release")]
    pred = [dict(step=11, type="grasp"), dict(step=12, type="grasp"), dict(step=55, type="release")]
    s = boundary_scores(pred, true, tolerance=2)
    assert s["precision"] == pytest.approx(1 / 3) and s["recall"] == 0.5


@pytest.mark.parametrize(
    "start,end,expected",
    [(0, 0, [0]), (0, 4, [0, 4]), (0, 5, [0, 5]), (0, 10, [0, 5, 10]), (3, 14, [3, 8, 13, 14]), (0, 6, [0, 5, 6])],
)
def test_macro_steps_every_five_frames_with_first_and_last(start, end, expected):
    assert macro_steps(Phase("pre-contact", start, end)) == expected
