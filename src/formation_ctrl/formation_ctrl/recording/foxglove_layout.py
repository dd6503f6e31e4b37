"""The Foxglove layout of the live view, generated from the interface table (pure).

:func:`layout` gives the layout of a stack with given robots and communication edges in the
format the Foxglove app imports and exports (``configById`` panel configurations, a
``layout`` mosaic tree); panel configurations are built with foxglove-sdk's
:mod:`foxglove.layouts` classes, whose keys are the app's. Panels:

* a 3D panel following ``world``: TF frames (robots' ``base_link``, ``virtual_centre``,
  ``desired`` frames) and the observer's markers;
* plots of the tracking errors e_i^x and e_i^y, of the coordination errors |sigma_ij| (the
  observer's ``coordination_errors``), of v_i and omega_i (the controllers' status) and of
  V (the observer's ``lyapunov``);
* a diagnostics summary of /diagnostics.

Every plot uses the message time the viewer sends (sim time: header stamps, else /clock), so
all panels share the run's time axis. ``config/foxglove/formation.json`` is this layout for the
paper's three robots (tests/unit/test_foxglove_layout.py keeps it current); ``scripts/view.sh
--layout FILE SCENARIO`` writes one for another scenario.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import foxglove.layouts as fl

from formation_ctrl.ros import interfaces as ifc

__all__ = ['LAYOUT_FILE', 'layout', 'layout_json']

#: The layout of the paper's three robots, relative to the repository root.
LAYOUT_FILE = 'config/foxglove/formation.json'
_COLOURS = (
    '#1f77b4',
    '#ff7f0e',
    '#2ca02c',
    '#d62728',
    '#9467bd',
    '#8c564b',
    '#e377c2',
    '#7f7f7f',
    '#bcbd22',
    '#17becf',
)


def _config(model: Any) -> dict[str, Any]:
    """A foxglove.layouts configuration as the app's JSON (keys as the app names them)."""
    value: dict[str, Any] = json.loads(model.to_json())
    return value


def _plot(title: str, series: Sequence[tuple[str, str, str]], y_label: str) -> dict[str, Any]:
    """A plot of ``(message path, label, colour)`` series against the message time."""
    config = _config(
        fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value=path, label=label, color=colour, timestamp_method='receiveTime'
                )
                for path, label, colour in series
            ],
            show_legend=True,
            legend_display='floating',
            show_x_axis_labels=True,
            show_y_axis_labels=True,
            is_synced=True,
            x_axis_val='timestamp',
            y_axis_label=y_label,
        )
    )
    config['foxglovePanelTitle'] = title
    return config


def _three_d() -> dict[str, Any]:
    markers = ifc.stack_topic(ifc.MARKERS)
    config = _config(
        fl.ThreeDeeConfig(
            follow_tf=ifc.WORLD_FRAME,
            follow_mode='follow-none',
            camera_state=fl.ThreeDeeCameraState(
                perspective=False, distance=14.0, phi=0.0, theta_offset=90.0
            ),
            scene=fl.BaseRendererSceneSettings(
                transforms=fl.BaseRendererTransforms(show_label=True, axis_size=0.3)
            ),
            topics={markers: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
        )
    )
    config['foxglovePanelTitle'] = 'formation (TF and markers, frame world)'
    return config


def _split(direction: str, first: Any, second: Any, percent: float = 50.0) -> dict[str, Any]:
    return {'direction': direction, 'first': first, 'second': second, 'splitPercentage': percent}


def _column(ids: Sequence[str]) -> Any:
    """Panels stacked evenly in a column (a mosaic tree of halves)."""
    if len(ids) == 1:
        return ids[0]
    head = len(ids) // 2
    return _split('column', _column(ids[:head]), _column(ids[head:]), 100.0 * head / len(ids))


def layout(robot_ids: Sequence[int], edges: Sequence[tuple[int, int]]) -> dict[str, Any]:
    """The live view's layout for these robots and communication edges (see the module)."""
    colours = {i: _COLOURS[col % len(_COLOURS)] for col, i in enumerate(robot_ids)}
    sigma = ifc.stack_topic(ifc.COORDINATION_ERRORS)

    def per_robot(topic: ifc.Topic, field: str, symbol: str) -> list[tuple[str, str, str]]:
        return [
            (f'{ifc.robot_topic(topic, i)}.{field}', f'{symbol}_{i}', colours[i])
            for i in robot_ids
        ]

    panels: dict[str, dict[str, Any]] = {
        '3D!formation': _three_d(),
        'Plot!tracking_x': _plot(
            'tracking errors e_i^x [m]',
            [
                (path, f'{label}^x', colour)
                for path, label, colour in per_robot(ifc.TRACKING_ERROR, 'ex', 'e')
            ],
            'e^x [m]',
        ),
        'Plot!tracking_y': _plot(
            'tracking errors e_i^y [m]',
            [
                (path, f'{label}^y', colour)
                for path, label, colour in per_robot(ifc.TRACKING_ERROR, 'ey', 'e')
            ],
            'e^y [m]',
        ),
        'Plot!coordination': _plot(
            'coordination errors |sigma_ij| [m]',
            [
                (f'{sigma}.data[{k}]', f'|sigma_{i}{j}|', _COLOURS[k % len(_COLOURS)])
                for k, (i, j) in enumerate(edges)
            ],
            '|sigma| [m]',
        ),
        'Plot!v': _plot(
            'v_i [m/s]',
            per_robot(ifc.STATUS, 'v', 'v'),
            'v [m/s]',
        ),
        'Plot!omega': _plot(
            'omega_i [rad/s]',
            per_robot(ifc.STATUS, 'omega', 'omega'),
            'omega [rad/s]',
        ),
        'Plot!lyapunov': _plot(
            'Lyapunov function V (eq. 9)',
            [(ifc.stack_topic(ifc.LYAPUNOV) + '.data', 'V', _COLOURS[0])],
            'V [-]',
        ),
        'DiagnosticSummary!health': {
            **_config(
                fl.DiagnosticsSummaryConfig(
                    topic_to_render=ifc.DIAGNOSTICS.name, sort_by_level=True, min_level=0
                )
            ),
            'foxglovePanelTitle': 'health (/diagnostics)',
        },
    }
    left = _split('column', '3D!formation', 'DiagnosticSummary!health', 75.0)
    plots = _column(
        [
            'Plot!tracking_x',
            'Plot!tracking_y',
            'Plot!coordination',
            'Plot!v',
            'Plot!omega',
            'Plot!lyapunov',
        ]
    )
    return {
        'configById': panels,
        'globalVariables': {},
        'userNodes': {},
        'playbackConfig': {'speed': 1.0},
        'layout': _split('row', left, plots, 55.0),
    }


def layout_json(robot_ids: Sequence[int], edges: Sequence[tuple[int, int]]) -> str:
    """:func:`layout` as the text of a layout file (indented, sorted keys, final newline)."""
    return json.dumps(layout(robot_ids, edges), indent=2, sort_keys=True) + '\n'
