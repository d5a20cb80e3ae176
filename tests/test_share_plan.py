"""How a batch is dealt to ranks from cost hints: groups kept together, costs balanced."""

from __future__ import annotations

from inverse.share_plan import plan_shares, round_robin

# 11 restart points of 19 columns each, a column's cost the distance to the end (m)
POINTS = [282.5 + 60.0 * i for i in range(11)]
HINTS = [(x, 1000.0 - x) for x in POINTS for _ in range(19)]


def _loads(owner, n):
    load = [0.0] * n
    for (_g, c), r in zip(HINTS, owner, strict=True):
        load[r] += c
    return load


def _groups_per_rank(owner, n):
    return [len({g for (g, _c), r in zip(HINTS, owner, strict=True) if r == k}) for k in range(n)]


def test_a_group_stays_on_few_ranks_and_the_costs_balance():
    for n in (2, 16, 64):
        owner = plan_shares(HINTS, n)
        load = _loads(owner, n)
        ideal = sum(c for _g, c in HINTS) / n
        biggest = max(c for _g, c in HINTS)
        assert max(load) <= ideal + biggest  # within one request of the ideal
        assert set(owner) == set(range(n))  # every rank has work
        if n <= 16:  # a rank meets fewer restart points than with round-robin
            rr = round_robin(len(HINTS), n)
            assert max(_groups_per_rank(owner, n)) < max(_groups_per_rank(rr, n))
        # contiguous runs: each of the n - 1 boundaries between ranks splits at most one group
        splits = sum(
            len({r for (g, _c), r in zip(HINTS, owner, strict=True) if g == x}) - 1 for x in POINTS
        )
        assert splits <= n - 1


def test_the_plan_is_deterministic_and_keeps_columns_together():
    owner = plan_shares(HINTS, 16)
    assert owner == plan_shares(HINTS, 16)
    for x in POINTS:  # a restart point's 19 columns on at most 6 of the 16 ranks
        assert len({r for (g, _c), r in zip(HINTS, owner, strict=True) if g == x}) <= 6


def test_requests_without_group_and_degenerate_cases():
    hints = [(None, 5.0), ("a", 1.0), (None, 1.0), ("a", 1.0), (None, 3.0)]
    owner = plan_shares(hints, 2)
    load = [sum(c for (_g, c), r in zip(hints, owner, strict=True) if r == k) for k in range(2)]
    assert sorted(load) == [5.0, 6.0]
    assert owner[1] == owner[3]  # the group's two cheap requests together
    assert owner[0] == 1  # rank 0, which drives the batch, takes the last run
    assert plan_shares(hints, 1) == [0] * 5
    assert plan_shares([], 4) == []
    assert plan_shares([(None, 0.0)] * 3, 2) == round_robin(3, 2)
