"""When a student's subtask ends: time limits from the demonstrations, the arm standing still,
and the subtask sequence the policy actor runs tick by tick."""

from __future__ import annotations

import numpy as np
import pytest

from moka_rt.policy.sequence import SubtaskSequence
from moka_rt.policy.stopping import StillnessWindow, SubtaskLimit, subtask_limit

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def test_the_limit_is_the_shorter_of_the_time_limit_and_the_demonstrations():
    from_demos = subtask_limit(0.2, 40.0, 20.2, 1.5)
    assert (from_demos.ticks, from_demos.seconds) == (152, pytest.approx(30.4))
    assert "1.5 x the longest demonstration (20.2 s)" in from_demos.origin
    assert subtask_limit(0.2, 10.0, 20.2, 1.5) == SubtaskLimit(50, 10.0, "the time limit")
    assert subtask_limit(0.2, 40.0, None, 1.5).seconds == 40.0
    assert subtask_limit(0.2, 40.0, 20.2, 0.0).seconds == 40.0
    assert subtask_limit(0.2, 0.0, None, 1.5) == SubtaskLimit(0, 0.0, "no limit")
    assert subtask_limit(0.2, 0.0, 8.0, 1.5).ticks == 60
    with pytest.raises(ValueError, match="period must be positive"):
        subtask_limit(0.0, 1.0, None, 1.5)


def test_stillness_needs_a_full_window_within_every_tolerance():
    window = StillnessWindow(3, distance_m=0.01, angle_rad=0.1, gripper_m=0.002)
    pose = np.array([0.5, 0.0, 0.3])
    assert not window.push(pose, IDENTITY, 0.04)
    assert not window.push(pose + 0.003, IDENTITY, 0.04)
    assert window.push(pose, IDENTITY, 0.041), "3 poses within 1 cm and 2 mm of gripper"
    assert not window.push(pose + np.array([0.02, 0, 0]), IDENTITY, 0.04), "moved 2 cm"
    window.reset()
    for _ in range(2):
        window.push(pose, IDENTITY, 0.04)
    assert not window.push(pose, IDENTITY, 0.03), "the gripper closed 1 cm"
    turned = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])  # 0.2 rad about x
    window.reset()
    for _ in range(2):
        window.push(pose, IDENTITY, 0.04)
    assert not window.push(pose, turned, 0.04), "the wrist turned 0.2 rad"
    assert not StillnessWindow(0).push(pose, IDENTITY, 0.04), "0 ticks: never still"


def sequence(limits_ticks, check_every=2, still_ticks=0):
    limits = [SubtaskLimit(t, t * 0.2, "the time limit") for t in limits_ticks]
    return SubtaskSequence(3, limits, check_every, StillnessWindow(still_ticks), 0.2)


def moving(tick: int) -> tuple[np.ndarray, np.ndarray, float]:
    return np.array([0.1 * tick, 0.0, 0.3]), IDENTITY, 0.04


def test_a_sequence_checks_periodically_and_moves_on_at_the_tick_a_check_holds():
    seq = sequence([10, 10], check_every=2)
    due = []
    for tick in range(5):
        due.append(seq.observe(*moving(tick)))
        assert seq.decide(False if due[-1] else None) is None
        seq.acted()
    assert due == [True, False, True, False, True]
    assert seq.observe(*moving(5)) is False
    assert seq.observe(*moving(6)) is False, "a second observe in a tick changes nothing"
    seq.acted()
    assert seq.observe(*moving(7)) is True
    end = seq.decide(True)
    assert (end.index, end.success, end.ticks, seq.current, seq.ticks) == (3, True, 6, 4, 0)
    assert seq.observe(*moving(8)) is True, "the new subtask is checked at its first tick"
    assert seq.decide(True).index == 4
    assert seq.finished and seq.current is None
    assert [e.success for e in seq.ends] == [True, True]


def test_a_subtask_fails_at_its_limit_after_one_last_check():
    seq = sequence([3], check_every=10)
    for tick in range(3):
        seq.observe(*moving(tick))
        seq.decide(None)
        seq.acted()
    assert seq.observe(*moving(3)) is True, "the check before the limit ends the subtask"
    end = seq.decide(False)
    assert (end.success, end.ticks) == (False, 3)
    assert "still false after 0.6 s (the time limit)" in end.reason
    assert seq.finished


def test_a_last_check_that_holds_at_the_limit_is_a_success():
    seq = sequence([1], check_every=10)
    seq.observe(*moving(0))
    seq.decide(None)
    seq.acted()
    assert seq.observe(*moving(1))
    assert seq.decide(True).success


def test_a_subtask_fails_once_the_arm_stood_still():
    seq = sequence([100], check_every=50, still_ticks=4)
    still = (np.array([0.5, 0.0, 0.3]), IDENTITY, 0.04)
    for _ in range(3):
        assert not seq.observe(*still) or seq.ticks == 0
        assert seq.decide(None if seq.ticks else False) is None
        seq.acted()
    assert seq.observe(*still) is True
    end = seq.decide(False)
    assert not end.success and "stood still for 0.8 s" in end.reason


def test_fail_ends_the_current_subtask():
    seq = sequence([5, 5])
    end = seq.fail("the sim's check failed: timeout")
    assert (end.index, end.success) == (3, False) and seq.finished
    assert seq.fail("again") is None


def test_a_sequence_needs_subtasks_and_a_check_period():
    with pytest.raises(ValueError, match="at least one tick"):
        sequence([5], check_every=0)
    with pytest.raises(ValueError, match="at least one subtask"):
        sequence([])
