"""Small scenario queries for the shell scripts.

usage: python -m formation_ctrl.cli.scenario_cli ids FILE      robot ids, space separated
       python -m formation_ctrl.cli.scenario_cli check FILE    validate; print a one-line summary
Exits 2 with the validation error (naming the key) if the scenario is invalid.
"""

from __future__ import annotations

import sys

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ('ids', 'check'):
        print(__doc__, file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args[1])
    except (ScenarioError, OSError) as err:
        print(f'scenario error: {err}', file=sys.stderr)
        return 2
    if args[0] == 'ids':
        print(' '.join(str(i) for i in scenario.robot_ids))
    else:
        print(
            f'{scenario.name}: {len(scenario.robot_ids)} robots, {len(scenario.edges)} edges, '
            f'{scenario.duration:g} s at {scenario.control_rate:g} Hz'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
