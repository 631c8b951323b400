"""Progress and cancel on the long stretches of a grow that used to report nothing: particle flow's
relaxing of the wood (one call of 50 rounds: 5.9 s without a report at attraction 1000). The
voxelizer's own progress and cancel are in test_voxelize.py."""
import pytest

from tree_growth.core import ellipsoid, grow
from tree_growth.core.errors import GrowCancelled
from tree_growth.core.generators import particle_flow as pf

CROWN = ellipsoid(center=(0, 0, 3.5), size=(3, 3, 3), resolution=48)


class EveryReport(pf.Progress):
    """The generators' Progress without its 0.05 s throttle: the test sees every report."""

    def __init__(self, progress=None, interval=0.0):
        super().__init__(progress, 0.0)


def test_particle_flows_relaxing_reports_every_round(monkeypatch):
    monkeypatch.setattr(pf, "Progress", EveryReport)
    seen, inside = [], []
    relax = pf._relax_rounds

    def watched(*args, **kwargs):
        first = len(seen)
        relax(*args, **kwargs)
        inside.append(seen[first:])

    monkeypatch.setattr(pf, "_relax_rounds", watched)
    grow(CROWN, "particle_flow", seed=0, progress=seen.append)
    (during,) = inside
    assert len(during) >= pf.RELAX_ROUNDS
    assert all(b >= a for a, b in zip(seen, seen[1:])) and seen[-1] == 1.0


def test_a_cancel_during_the_relaxing_stops_particle_flow_there(monkeypatch):
    monkeypatch.setattr(pf, "Progress", EveryReport)
    rounds = []
    relax = pf._relax_rounds

    def counted(*args, report=None, **kwargs):
        def told(share):
            rounds.append(share)
            report(share)
        return relax(*args, report=told, **kwargs)

    def cancel_in_the_relaxing(fraction):
        if rounds:
            raise GrowCancelled("the grow was cancelled")

    joined = []
    monkeypatch.setattr(pf, "_relax_rounds", counted)
    monkeypatch.setattr(pf, "join_crossing_limbs", lambda *a, **k: joined.append(1))
    with pytest.raises(GrowCancelled):
        grow(CROWN, "particle_flow", seed=0, progress=cancel_in_the_relaxing)
    assert len(rounds) == 1 and not joined  # stopped at the first round's report


def _held_until_a_report(monkeypatch, name, heard):
    """particle_flow's first call of ``name`` (the full grid's; the coarse funnel's is short) waits
    up to 10 s for a progress report to arrive while it runs: with nothing reporting meanwhile (one
    20 s kernel call at detail 512 did not) none comes. Returns a progress callback."""
    import threading
    real = getattr(pf, name)
    running, reported = threading.Event(), threading.Event()

    def held(*args):
        if not heard:
            running.set()
            heard.append(reported.wait(10.0))
            running.clear()
        return real(*args)

    def report(fraction):
        if running.is_set():
            reported.set()
            return True
        return False

    monkeypatch.setattr(pf, name, held)
    return report


@pytest.mark.parametrize("name", ["exit_seeds", "exit_guide"])
def test_particle_flows_exit_guide_is_reported_while_it_runs(monkeypatch, name):
    heard = []
    report = _held_until_a_report(monkeypatch, name, heard)
    skeleton = grow(CROWN, "particle_flow", seed=0, progress=report)
    assert heard == [True] and skeleton.equals(grow(CROWN, "particle_flow", seed=0))


def test_a_cancel_while_the_exit_guide_runs_stops_particle_flow_there(monkeypatch):
    heard = []
    report = _held_until_a_report(monkeypatch, "exit_guide", heard)
    flowed = []
    monkeypatch.setattr(pf, "simulate_flow", lambda *a, **k: flowed.append(1))

    def cancel_during_the_guide(fraction):
        if report(fraction):
            raise GrowCancelled("the grow was cancelled")

    with pytest.raises(GrowCancelled):
        grow(CROWN, "particle_flow", seed=0, progress=cancel_during_the_guide)
    assert not flowed


@pytest.mark.parametrize("hooks", [{"progress": 5}, {"progress": "fast"}, {"timings": "t"}, {"timings": {}}],
                         ids=["progress-number", "progress-text", "timings-text", "timings-dict"])
@pytest.mark.parametrize("entry", ["grow_tree", "grow_request"])
def test_a_progress_or_timings_of_the_wrong_kind_is_one_clear_error_before_any_work(entry, hooks, monkeypatch):
    from tree_growth.core import pipeline
    from tree_growth.core.errors import TreeGrowthError
    from tree_growth.core.settings import GrowRequest
    grown = []
    monkeypatch.setattr(pipeline, "grow", lambda *a, **k: grown.append(1))
    with pytest.raises(TreeGrowthError, match="progress must be a function|timings must be a pipeline.Timings"):
        if entry == "grow_tree":
            pipeline.grow_tree(CROWN, "fractal", 0, **hooks)
        else:
            request = GrowRequest.build(generator="fractal", crown={"shape": "ellipsoid"}, voxels={"resolution": 64})
            pipeline.grow_request(request, **hooks)
    assert not grown


def test_the_stage_progress_maps_a_stage_into_its_share_of_the_bar():
    from tree_growth.core.pipeline import stage_progress
    seen = []
    report = stage_progress(seen.append, 0.1, 0.95)
    for fraction in (0.0, 0.5, 1.0, 2.0, -1.0):
        report(fraction)
    assert seen == pytest.approx([0.1, 0.525, 0.95, 0.95, 0.1])
    assert stage_progress(None, 0.0, 0.1) is None
