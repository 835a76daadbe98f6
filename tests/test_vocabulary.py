"""One vocabulary: every Config field is a name of moma.config.VOCABULARY, each concept has one name."""

from __future__ import annotations

import dataclasses

import pytest

from moma.algorithms import LEARNERS, get_learner
from moma.config import VOCABULARY, related_names, renamed


def fields_by_learner() -> dict[str, list[str]]:
    return {name: [f.name for f in dataclasses.fields(get_learner(name).Config)] for name in LEARNERS}


def test_the_table_gives_each_name_one_meaning():
    replaced = [old for term in VOCABULARY.values() for old in term.replaces]
    assert len(replaced) == len(set(replaced)), "a replaced name points to two new names"
    for old in replaced:
        learner, _, bare = old.rpartition(".")
        assert not learner or learner in LEARNERS, old
        # an unqualified old name is gone everywhere: it cannot also be a current name
        assert learner or bare not in VOCABULARY, f"{old} is both replaced and current"
    assert all(term.meaning for term in VOCABULARY.values())


def test_every_field_of_every_config_is_in_the_table():
    unknown = sorted(f"{learner}.{name}" for learner, names in fields_by_learner().items() for name in names
                     if name not in VOCABULARY and renamed(name, learner) is None)
    assert not unknown, f"add these to moma.config.VOCABULARY: {unknown}"


def test_no_config_uses_a_replaced_name():
    old = sorted(f"{learner}.{name} -> {renamed(name, learner)}" for learner, names in fields_by_learner().items()
                 for name in names if renamed(name, learner) is not None)
    assert not old, old


def test_renamed_and_related_names_by_hand():
    assert renamed("total_timesteps") == "steps" and renamed("eval_freq") == "eval_every"
    assert renamed("learning_rate") == "lr" and renamed("discrete_hidden") == "hidden_discrete"
    assert renamed("n_trajs") == "n_trajectories"
    assert renamed("steps") is None and renamed("steps", "bc") is None  # BC's steps are its run's length
    assert renamed("steps", "dagger") == "updates_per_round"  # DAgger's are per round: another concept
    assert related_names("steps") == ["steps", "total_timesteps"]
    assert related_names("learning_rate", "bc") == ["lr", "learning_rate", "lr_pi"]
    assert related_names("steps", "dagger")[0] == "updates_per_round"
    assert related_names("no_such_name") == []
