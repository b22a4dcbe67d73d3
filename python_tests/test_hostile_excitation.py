"""Hostile excitation parameters: bounded by the size of the profile they imply (refused before anything
is allocated), and no degenerate profile (one that identify would refuse) is written; each refusal is
one line naming the option, nothing is written."""

from __future__ import annotations

import os
import resource

import pytest

import test_hostile as hostile
from piezo_uio.identification.excitation import profiles

refused, run = hostile.refused, hostile.run


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("args,says", [
    (["--sample-time", "1e-9"], "samples"),
    (["--hold", "3600"], "--hold"),
    (["--frequency", "1e-6"], "samples"),
    (["--frequency", "1e-9"], "samples"),
    (["--periods", "1000"], "--periods"),
    (["--sample-time", "1"], "--sample-time"),
    (["--sample-time", "0.05", "--profile", "step-y"], "before the step"),
    (["--sample-time", "0.2", "--profile", "push-y"], "--sample-time"),
    (["--amplitude", "1e-13"], "--amplitude"),
    (["--step", "1e-13", "--profile", "step-z"], "--step"),
    (["--step", "0", "--profile", "step-z"], "step"),
])
def test_excitation_parameters_are_bounded_before_allocating(here, capsys, args, says):
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (min(hard, 3 << 30) if hard > 0 else 3 << 30, hard))
    try:  # (under 3 GB of address space: a profile of 1e10 samples would be "out of memory", not refused)
        refused(here, ["excitation", "-o", "exc"] + args + ["-q"], capsys, says)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    assert not os.path.exists("exc")


def test_the_default_profiles_pass_and_the_cap_is_what_it_says():
    from piezo_uio.identification.excitation import MAX_PROFILE_SAMPLES

    table = profiles()
    assert all(U.shape[0] < MAX_PROFILE_SAMPLES for U, _F, _c in table.values())
    with pytest.raises(Exception, match="more than"):
        profiles(hold=MAX_PROFILE_SAMPLES * 5e-5 / 4 + 1.0)
