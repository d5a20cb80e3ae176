"""Which rank evaluates which request of a batch, from the forward's cost hints.

A forward that runs some requests together (``batch``: Jacobian columns of one incumbent and
restart point in one batched time loop) and whose requests differ in cost (a column restarted
early runs longer) is served better by whole runs of a group on one rank than by a round-robin
deal, which leaves every rank one column of each group. :func:`plan_shares` cuts the batch, in
group order, into one contiguous run of near-equal cost per rank. The plan decides only where a
request runs, never its result.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

__all__ = ["plan_shares", "round_robin"]


def round_robin(n_requests: int, n_ranks: int) -> list[int]:
    """Request j to rank ``j % n_ranks``."""
    return [j % n_ranks for j in range(n_requests)]


def plan_shares(hints: Sequence[tuple[Hashable | None, float]], n_ranks: int) -> list[int]:
    """The rank (0..n_ranks-1) of each request.

    hints : per request ``(group, cost)``: requests of one group (not None) run together when
        on one rank; cost in any unit common to the batch (e.g. metres simulated).

    The requests in group order (the groups in the order they first appear, a group's
    requests in theirs; a request with group None alone) are cut into ``n_ranks`` contiguous
    runs of near-equal cost: a request goes to the run its cost's midpoint falls in, so each
    rank's cost is the ideal ``total / n_ranks`` to within one request, and a rank meets few
    groups. Rank 0, which also drives the batch, takes the last run. Deterministic.
    """
    n = len(hints)
    if n == 0:
        return []
    if n_ranks <= 1:
        return [0] * n
    costs = [max(float(c), 0.0) for _g, c in hints]
    total = sum(costs)
    if not total > 0.0:
        return round_robin(n, n_ranks)
    target = total / n_ranks
    groups: dict = {}
    for j, (g, _c) in enumerate(hints):
        groups.setdefault(("alone", j) if g is None else ("group", g), []).append(j)
    owner = [0] * n
    done = 0.0
    for members in groups.values():
        for j in members:
            run = min(int((done + 0.5 * costs[j]) / target), n_ranks - 1)
            owner[j] = n_ranks - 1 - run
            done += costs[j]
    return owner
