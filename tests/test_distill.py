"""DAgger (learning.distill) on the toy task: a GRU student that drives from the start learns the
PPO teacher's behaviour, the teacher drives as often as its schedule says, and a resumed
distillation equals the uninterrupted one."""

import dataclasses

import numpy as np
import pytest

from learning.distill import DistillConfig, distill
from learning.networks import NetworkConfig
from learning.toy import PointMassEnv
from learning.train import read_metrics
from tests.test_learning import RESUME_TOL, _toy_train

STUDENT = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio", "privileged"), actor_hidden=(32,),
                        critic_hidden=(32,), gru_size=16, action_dim=1)


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    root = tmp_path_factory.mktemp("teacher")
    _, history = _toy_train(root, 40)
    assert np.mean([h["train/episode_return"] for h in history[-5:]]) > 38
    return root / "run" / "checkpoint"


def _distill(teacher, run, iterations, resume=False, **kw):
    env = PointMassEnv()
    cfg = DistillConfig(iterations=iterations, checkpoint_every=5, unroll=50, minibatches=2, learning_rate=3e-3,
                        network=STUDENT, **kw)
    distill(env, env.nworld, cfg, teacher, run, resume=resume)
    return read_metrics(run)


def test_student_driving_from_the_start_learns_the_teacher(teacher, tmp_path):
    """Extreme Parkour's DAgger (the student always drives): the student's own episodes go from
    the untrained ~20 to the teacher's level, the action error falls tenfold."""
    rows = _distill(teacher, tmp_path / "s", 20, teacher_prob=0.0)
    assert all(r["distill/teacher_share"] == 0.0 for r in rows)
    first, last = rows[0], rows[-1]
    assert first["train/episode_return"] < 30
    assert np.mean([r["train/episode_return"] for r in rows[-3:]]) > 38
    assert last["distill/action_loss"] < first["distill/action_loss"] / 10


def test_teacher_share_follows_its_schedule(teacher, tmp_path):
    cfg = DistillConfig(teacher_prob=1.0, teacher_decay=0.5)
    assert float(cfg.teacher_share(3)) == pytest.approx(0.125)
    rows = _distill(teacher, tmp_path / "t", 3, teacher_prob=1.0, teacher_decay=1.0)
    assert all(r["distill/teacher_share"] == 1.0 for r in rows)  # every episode driven by the teacher


def test_resumed_distillation_equals_the_uninterrupted_one(teacher, tmp_path):
    straight = _distill(teacher, tmp_path / "a", 7, teacher_prob=0.5, teacher_decay=0.9)
    _distill(teacher, tmp_path / "b", 5, teacher_prob=0.5, teacher_decay=0.9)
    resumed = _distill(teacher, tmp_path / "b", 7, resume=True, teacher_prob=0.5, teacher_decay=0.9)
    assert [r["iteration"] for r in resumed] == list(range(1, 8))
    for a, b in zip(straight, resumed):
        for k in set(a) - {"train/steps_per_s"}:
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)
