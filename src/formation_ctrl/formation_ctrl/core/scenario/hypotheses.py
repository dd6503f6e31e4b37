"""The hypotheses of Theorems 3.1 and 3.2: which a scenario's gains lose, and what still holds."""

from __future__ import annotations

from collections.abc import Sequence

from formation_ctrl.core.scenario.model import Edge, RobotSpec, components

__all__ = ['hypothesis_warnings']


def _ids_text(ids: Sequence[int]) -> str:
    shown = ', '.join(map(str, ids[:8]))
    return shown + (f', ... ({len(ids)} robots)' if len(ids) > 8 else '')


def _guarantees(robots: Sequence[RobotSpec], edges: Sequence[Edge]) -> str:
    """What the paper's proof still gives, axis by axis (see :func:`hypothesis_warnings`)."""
    ids = [r.id for r in robots]
    parts = []
    for axis in ('x', 'y'):
        tracking = {r.id for r in robots if getattr(r.gains, f'c_{axis}e') > 0.0}
        pairs = [(e.i, e.j) for e in edges if getattr(e, f'c_{axis}') > 0.0]
        track: list[int] = []
        groups: list[str] = []
        alone: list[int] = []
        for group in components(ids, pairs):
            if tracking.intersection(group):
                track.extend(group)
            elif len(group) > 1:
                groups.append('{' + _ids_text(group) + '}')
            else:
                alone.append(group[0])
        said = []
        if track:
            every = len(track) == len(ids)
            said.append('e -> 0 for ' + ('every robot' if every else 'robots ' + _ids_text(track)))
        if groups:
            said.append('equal e (coordination) within ' + ', '.join(groups[:4]))
        if alone:
            said.append('no convergence of e for robots ' + _ids_text(alone))
        parts.append(f'along {axis}: ' + '; '.join(said))
    return '; '.join(parts)


def hypothesis_warnings(
    source: str, robots: Sequence[RobotSpec], edges: Sequence[Edge]
) -> tuple[str, ...]:
    """Warnings for gains outside the hypotheses of Theorem 3.1 and Theorem 3.2.

    Theorem 3.1 (tracking) needs c_xe > 0 and c_ye > 0 for every robot (any c_ij >= 0, any
    graph). Theorem 3.2 (coordination) needs C_i^e = 0 for every robot and c_ij^x > 0,
    c_ij^y > 0 on every communicating pair (Remark 3.3: per connected component). Outside both,
    the scenario loads with one warning per lost hypothesis (a robot with one tracking axis
    zero, robots without tracking gains among tracking ones, an edge with one axis zero under
    the coordination law), each ending with what the paper's proof still gives: its steps up to
    eq. (12) use only C >= 0, C_ij = C_ji, c_theta > 0 and the v^d, omega^d conditions, so V
    never increases, every theta_e -> 0 and A^nu e^nu -> 0 per axis nu; hence along nu the
    errors tend to 0 in every connected component (of the edges with c_ij^nu > 0) that holds a
    robot with c^{nu e} > 0 (its block of A^nu is non-singular), to a common value in a
    component without one (a Laplacian), and nothing more for a robot alone without one.
    """
    tracking = [r for r in robots if r.gains.c_xe > 0.0 and r.gains.c_ye > 0.0]
    if len(tracking) == len(robots):
        return ()  # Theorem 3.1
    coordination = all(r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0 for r in robots)
    lost: list[str] = []
    if coordination:
        theorem = 'Theorem 3.2 (needs c_ij^x > 0 and c_ij^y > 0 on every communicating pair)'
        for k, e in enumerate(edges):
            if (e.c_x == 0.0) != (e.c_y == 0.0):
                zero, other = ('c_x', 'c_y') if e.c_x == 0.0 else ('c_y', 'c_x')
                lost.append(
                    f'edges[{k}] ({e.i}-{e.j}): {zero} = 0 but {other} = '
                    f'{getattr(e, other):g}: outside {theorem}'
                )
    else:
        theorem = (
            'Theorem 3.1 (needs c_xe > 0 and c_ye > 0 for every robot) and Theorem 3.2 '
            '(needs C_i^e = 0 for every robot)'
        )
        for k, r in enumerate(robots):
            g = r.gains
            if (g.c_xe == 0.0) != (g.c_ye == 0.0):
                zero, other = ('c_xe', 'c_ye') if g.c_xe == 0.0 else ('c_ye', 'c_xe')
                lost.append(
                    f'robots[{k}].gains (id {r.id}): {zero} = 0 but {other} = '
                    f'{getattr(g, other):g}: outside {theorem}'
                )
        without = [
            (k, r) for k, r in enumerate(robots) if r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0
        ]
        if without:
            k, r = without[0]
            lost.append(
                f'robots[{k}].gains (id {r.id}): C^e = 0 for robots '
                f'{_ids_text([w.id for _, w in without])} while others track: outside {theorem}'
            )
    if not lost:
        return ()
    still = (
        'still guaranteed (the proof up to eq. (12)): V never increases, every theta_e -> 0, '
        + _guarantees(robots, edges)
    )
    return tuple(f'{source}: {what}; {still}' for what in lost)
