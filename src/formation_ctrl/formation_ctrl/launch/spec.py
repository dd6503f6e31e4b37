"""The stack as data: which processes a run starts, in which order, with which arguments.

Pure (no process is started here, nothing of rclpy is imported): :meth:`StackSpec.create`
turns the launcher's options into a validated, frozen :class:`StackSpec` (every option and the
scenario are checked before anything starts, and an error names the option and its value);
:func:`processes` turns that into the ordered :class:`ProcessSpec` list:

0. with ``--discovery server[:PORT]``, the Fast DDS Discovery Server, first of all (the
   supervisor waits until it is up, and stops it last); see :class:`Discovery`;
1. the recorder (unless ``record`` is off), first, so that its subscriptions exist before
   anything is published;
2. with ``view``, the observer (markers) and the viewer (the Foxglove bridge); then the
   virtual centre;
3. one controller per robot, in scenario order, in namespace ``/robot{i}``; with
   ``robots_per_process`` K > 1, K robots per process (``controller_group``: still one node per
   robot, each in its own namespace, see :mod:`formation_ctrl.ros.controller_group`);
4. the simulator, last: it waits for every node above (``wait_for_nodes``), then starts t = 0.

The launcher knows each node's parameters by name only (:data:`ROLES`, the names each node
declares; tests/unit/test_launch_spec.py checks them against the nodes' sources). A few are set
by the launcher itself: those an option sets (``duration``, ``real_time_factor``, ``v_max``,
``omega_max``, ``link_delay_steps``, ``link_loss``, ``summary``, ``output``, and the extra nodes
of ``wait_for_nodes``) may be given as ``--param`` too and are then checked like the option;
the rest (``scenario``, ``scenario_digest``, ``robot_id``, ``lockstep``, ``use_sim_time``) only
the launcher sets, so that every node of a run agrees on them. The launcher validates the
scenario once; ``scenario_digest`` lets each node load it without repeating the expensive
checks (:func:`formation_ctrl.core.scenario.load_scenario`).
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import secrets
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import InitVar, dataclass
from pathlib import Path

import yaml

from formation_ctrl.core.errors import ParameterError, shorten
from formation_ctrl.core.paths import repository_root
from formation_ctrl.core.scenario import Scenario, load_scenario

__all__ = [
    'DEFAULT_SERVER_PORT',
    'DISCOVERY_ROLE',
    'EXECUTORS',
    'GROUP_EXECUTABLE',
    'MAX_RUN_ID',
    'ROLES',
    'Discovery',
    'NodeParam',
    'ProcessSpec',
    'Role',
    'StackSpec',
    'controller_groups',
    'discovery_server_process',
    'new_run_id',
    'processes',
    'resolve_scenario',
    'ros_value',
]

#: Values of FORMATION_EXECUTOR the nodes understand (formation_ctrl.ros.runner.EXECUTORS).
EXECUTORS = ('single', 'events', 'lean')

#: Parameters rclpy declares on every node.
_RCLPY_PARAMETERS = frozenset({'use_sim_time'})

#: The process role of the Fast DDS Discovery Server (not a node: no parameters).
DISCOVERY_ROLE = 'discovery'
#: Fast DDS's default Discovery Server port.
DEFAULT_SERVER_PORT = 11811
#: The controllers' executable for several robots in one process (formation_ctrl.ros).
GROUP_EXECUTABLE = 'controller_group'
#: Roles that read the whole ROS graph (a Discovery Server client sees only the endpoints it
#: matches; these become super clients): the start-up gate, the recorder, the live view.
_INTROSPECTING = frozenset({'sim', 'recorder', 'viewer'})
#: The Discovery Server's line on stdout once it listens.
_SERVER_READY = 'Server is running'


@dataclass(frozen=True)
class Role:
    """One kind of node of the stack: its executable and the parameter names it declares."""

    name: str
    title: str
    package: str
    executable: str
    parameters: frozenset[str]

    def executable_path(self, install: Path) -> Path:
        return install / self.package / 'lib' / self.package / self.executable


def _names(text: str) -> frozenset[str]:
    return frozenset(text.split())


ROLES: Mapping[str, Role] = {
    role.name: role
    for role in (
        Role('sim', 'the simulator', 'unicycle_sim', 'unicycle_sim', _names("""
            scenario scenario_digest run_id lockstep rate real_time_factor duration cmd_timeout
            deadline
            twist_commands contact_distance wait_for_stack wait_for_nodes startup_timeout
            step_timeout clock_period progress_period summary tf_rate""")),
        Role('virtual_center', 'the virtual centre', 'formation_ctrl', 'virtual_center',
             _names('scenario scenario_digest run_id lead_time tf_rate')),
        Role('controller', 'the controllers', 'formation_ctrl', 'controller', _names("""
            scenario scenario_digest robot_id run_id lockstep stale_after v_max omega_max
            link_delay_steps link_loss link_seed wait_for_neighbours status_period
            cmd_vel_stamped""")),
        Role('recorder', 'the recorder', 'formation_ctrl', 'recorder', _names("""
            topics scenario scenario_digest all_topics exclude discovery_period output bags_root
            name log_time flush_period compression chunk_size qos_depth report_period drain_quiet
            drain_timeout""")),
        Role('observer', 'the observer', 'formation_ctrl', 'observer',
             _names("""scenario scenario_digest rate trail_length sigma_good sigma_bad
                 poll_rate queue_depth""")),
        Role('viewer', 'the live view', 'formation_ctrl', 'viewer',
             _names('host port exclude discovery_period poll_period')),
    )
}  # fmt: skip

#: Parameters an option sets: (role, parameter) -> (StackSpec field, the option).
_OPTION_PARAMETERS: Mapping[tuple[str, str], tuple[str, str]] = {
    ('sim', 'duration'): ('duration', '--duration'),
    ('sim', 'real_time_factor'): ('rate', '--rate'),
    ('sim', 'wait_for_nodes'): ('wait_for', 'wait_for'),
    ('sim', 'summary'): ('summary', '--logs'),
    ('controller', 'v_max'): ('v_max', '--v-max'),
    ('controller', 'omega_max'): ('omega_max', '--omega-max'),
    ('controller', 'link_delay_steps'): ('link_delay', '--link-delay'),
    ('controller', 'link_loss'): ('link_loss', '--link-loss'),
    ('recorder', 'output'): ('bag', '--bag'),
}

#: Parameters only the launcher sets, and why.
_FIXED_PARAMETERS: Mapping[str, str] = {
    'scenario': 'the SCENARIO argument sets it for every node',
    'scenario_digest': 'the launcher validates the scenario once and passes its digest',
    'robot_id': 'the launcher starts one controller per robot of the scenario',
    'lockstep': 'every node of a run is in the same mode: use --lockstep',
    'use_sim_time': 'the launcher sets it (the nodes follow /clock, the simulator publishes it)',
    'run_id': 'the launcher draws one per run and gives it to every node: use --run-id N',
}

#: Run ids are unsigned 32-bit; 0 means "no run id" (a node with run id 0 accepts any).
MAX_RUN_ID = 2**32 - 1


def _is_fixed(role: str, name: str) -> bool:
    return name in _FIXED_PARAMETERS and (name in ROLES[role].parameters or name == 'use_sim_time')


@dataclass(frozen=True)
class NodeParam:
    """An extra ROS parameter for every node of one role, passed as ``-p NAME:=VALUE``.

    ``value`` is kept as given (ROS parses it as YAML), so a value with spaces or a list
    reaches the node intact as one argument.
    """

    role: str
    name: str
    value: str

    @classmethod
    def parse(cls, text: str, role: str | None = None) -> NodeParam:
        """``NODE:NAME:=VALUE`` (or ``NAME:=VALUE`` when ``role`` is given)."""
        shape = 'NAME:=VALUE' if role else 'NODE:NAME:=VALUE'
        rest = text
        if role is None:
            role, sep, rest = text.partition(':')
            if not sep:
                raise ParameterError(f'--param {text!r}: expected {shape}')
        name, sep, value = rest.partition(':=')
        if not sep or not name:
            raise ParameterError(f'--param {text!r}: expected {shape}')
        return cls(role, name, value)

    @property
    def text(self) -> str:
        return f'{self.role}:{self.name}:={self.value}'

    def check(self) -> None:
        """A ParameterError unless the role exists and declares the parameter."""
        if self.role not in ROLES:
            raise ParameterError(
                f'--param {self.text!r}: unknown node {self.role!r} (choose {", ".join(ROLES)})'
            )
        role = ROLES[self.role]
        if (self.role, self.name) in _OPTION_PARAMETERS:
            return
        if _is_fixed(self.role, self.name):
            raise ParameterError(
                f'--param {self.text!r}: {self.name} is not settable: '
                f'{_FIXED_PARAMETERS[self.name]}'
            )
        if self.name not in role.parameters | _RCLPY_PARAMETERS:
            raise ParameterError(
                f'--param {self.text!r}: unknown parameter {self.name!r} of {role.title} '
                f'(known: {", ".join(sorted(role.parameters))})'
            )


@dataclass(frozen=True)
class Discovery:
    """How the nodes find each other: the ``--discovery`` option, parsed and checked.

    * ``local`` (default): as the environment says (scripts/env.sh: ``LOCALHOST`` discovery,
      about 32 participants per host: Fast DDS probes that many participant ports);
    * ``server[:PORT]``: a Fast DDS Discovery Server on this host, 127.0.0.1:PORT (default
      :data:`DEFAULT_SERVER_PORT`); ``run`` starts it first and stops it last, the per-node
      scripts connect to it (start one by hand with scripts/discovery_server.sh);
    * ``server:HOST:PORT``: an existing server elsewhere (nothing is started);
    * ``static:PEER[,PEER...]``: ``ROS_STATIC_PEERS`` (addresses or host names of the other
      hosts), with ``LOCALHOST`` discovery: unicast to those peers only, no multicast.

    In server mode every node gets ``ROS_DISCOVERY_SERVER``; the nodes that read the whole graph
    (the simulator's start-up gate, the recorder, the live view) are super clients
    (``ROS_SUPER_CLIENT=TRUE``): a plain client learns only the endpoints it matches.
    """

    mode: str = 'local'
    host: str = '127.0.0.1'
    port: int = DEFAULT_SERVER_PORT
    #: ``run`` starts the server itself (``server[:PORT]``).
    start: bool = False
    peers: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str, label: str = '--discovery') -> Discovery:
        """``local``, ``server``, ``server:PORT``, ``server:HOST:PORT`` or ``static:PEERS``."""
        mode, _, rest = text.partition(':')
        given = f'{label} {text!r}'
        if mode == 'local' and not rest:
            return cls()
        if mode == 'server':
            host, _, port_text = rest.rpartition(':')
            if not rest:
                return cls('server', start=True)
            if not port_text.isdigit() or not 0 < int(port_text) < 65536:
                raise ParameterError(f'{given}: PORT must be a number in 1..65535')
            if not host:
                return cls('server', port=int(port_text), start=True)
            _check_host(host, given)
            return cls('server', host=host, port=int(port_text))
        if mode == 'static':
            peers = tuple(p.strip() for p in rest.replace(';', ',').split(','))
            if not rest or not all(peers):
                raise ParameterError(f'{given}: give the peers, e.g. static:10.0.0.2,10.0.0.3')
            for peer in peers:
                _check_host(peer, given)
            return cls('static', peers=peers)
        raise ParameterError(
            f'{given}: expected local, server[:PORT], server:HOST:PORT or static:PEER[,PEER...]'
        )

    @property
    def server(self) -> str:
        """``HOST:PORT`` of the Discovery Server (server mode)."""
        return f'{self.host}:{self.port}'

    def env(self, role: str) -> tuple[tuple[str, str], ...]:
        """The environment variables a process of ``role`` gets (local: none)."""
        if self.mode == 'server':
            super_client = 'TRUE' if role in _INTROSPECTING else 'FALSE'
            return (('ROS_DISCOVERY_SERVER', self.server), ('ROS_SUPER_CLIENT', super_client))
        if self.mode == 'static':
            return (
                ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),
                ('ROS_STATIC_PEERS', ';'.join(self.peers)),
                ('ROS_DISCOVERY_SERVER', ''),
            )
        return ()


def _check_host(host: str, given: str) -> None:
    """A ParameterError unless ``host`` is an IPv4 address or a plausible host name."""
    try:
        ipaddress.IPv4Address(host)
        return
    except ValueError:
        pass
    labels = host.split('.')
    if not all(label and label.replace('-', '').isalnum() for label in labels):
        raise ParameterError(f'{given}: {host!r} is not an IPv4 address or a host name')


@dataclass(frozen=True)
class ProcessSpec:
    """One process of a run, as the supervisor starts it."""

    name: str
    role: str
    argv: tuple[str, ...]
    #: Variables set for this process on top of the launcher's environment.
    env: tuple[tuple[str, str], ...] = ()
    #: Its stdout and stderr go here (None: inherited, for a start by hand).
    log: Path | None = None
    #: Its output is also shown on the launcher's terminal (the simulator's progress lines).
    terminal: bool = False
    #: The supervisor starts the next process only once this text is in its log ('' = at
    #: once; the Discovery Server, which every later process needs).
    ready: str = ''


@dataclass(frozen=True)
class StackSpec:
    """A validated description of one run (build it with :meth:`create`)."""

    scenario_path: Path
    scenario: Scenario
    lockstep: bool = False
    #: Run length [s]; None: the scenario's.
    duration: float | None = None
    #: Real-time factor (sim s per wall s); lockstep 0 = as fast as possible. None: 1 in real
    #: time, 0 in lockstep.
    rate: float | None = None
    record: bool = True
    #: The recorder's bag directory (absolute; with ``record``).
    bag: Path | None = None
    #: Node logs go here, one ``<name>.log`` per process (None: to the terminal).
    logs: Path | None = None
    #: Actuator limits of every controller [m/s, rad/s]; 0 = none; None: the node's default.
    v_max: float | None = None
    omega_max: float | None = None
    #: Injected link delay [steps] and loss probability on every neighbour link.
    link_delay: int | None = None
    link_loss: float | None = None
    params: tuple[NodeParam, ...] = ()
    #: FORMATION_EXECUTOR for every node (None: the nodes' default).
    executor: str | None = None
    #: Further nodes (full names) the simulator waits for, e.g. a test's probe.
    wait_for: tuple[str, ...] = ()
    #: Where the simulator writes its end-of-run summary (JSON); None: nowhere.
    summary: Path | None = None
    #: Start the live view too: the observer (markers) and the Foxglove bridge (viewer).
    view: bool = False
    #: Robots per controller process (the last process may have fewer); 1 = one per robot.
    robots_per_process: int = 1
    #: How the nodes discover each other (``--discovery``).
    discovery: Discovery = Discovery()  # noqa: RUF009 (frozen)
    #: The run id every node that declares ``run_id`` gets (1..MAX_RUN_ID; 0: none, the
    #: nodes accept messages of any run).
    run_id: int = 0
    #: How the options were given, for error messages: field -> label (default: the option).
    labels: InitVar[Mapping[str, str] | None] = None

    def __post_init__(self, labels: Mapping[str, str] | None) -> None:
        for param in self.params:
            param.check()
            if (param.role, param.name) in _OPTION_PARAMETERS:
                raise ParameterError(
                    f'--param {param.text!r}: set through StackSpec.'
                    f'{_OPTION_PARAMETERS[param.role, param.name][0]}'
                )
        for name in dataclasses.fields(self):
            check = _CHECKS.get(name.name)
            if check is not None:
                check(self, (labels or {}).get(name.name, _option(name.name)))

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return self.scenario.robot_ids

    @property
    def mode(self) -> str:
        return 'lockstep' if self.lockstep else 'real time'

    @classmethod
    def create(
        cls,
        scenario: str | Path,
        *,
        lockstep: bool = False,
        duration: float | None = None,
        rate: float | None = None,
        record: bool = True,
        bag: str | Path | None = None,
        logs: str | Path | None = None,
        v_max: float | None = None,
        omega_max: float | None = None,
        link_delay: int | None = None,
        link_loss: float | None = None,
        params: Iterable[NodeParam | str] = (),
        executor: str | None = None,
        wait_for: Sequence[str] = (),
        summary: str | Path | None = None,
        view: bool = False,
        robots_per_process: int = 1,
        discovery: Discovery | str | None = None,
        run_id: int | None = None,
        root: Path | None = None,
        now: float | None = None,
    ) -> StackSpec:
        """Validate the options and the scenario (found as a path or a name under config/).

        Raises ParameterError naming the option and value, or ScenarioError naming the
        scenario's key. ``bag`` defaults to ``bags/<scenario>-<YYYYmmdd-HHMMSS>`` (at ``now``,
        seconds since the epoch) and must not exist yet. ``params`` are ``NODE:NAME:=VALUE``
        texts or NodeParams; a parameter an option sets becomes that option (given both
        ways: an error). ``run_id``: 1..MAX_RUN_ID (None: no run id; the launcher's ``run``
        draws one with :func:`new_run_id`).
        """
        base = repository_root() if root is None else root
        path = resolve_scenario(scenario, base)
        loaded = load_scenario(path)
        options: dict[str, object] = {
            'duration': duration,
            'rate': rate,
            'v_max': v_max,
            'omega_max': omega_max,
            'link_delay': link_delay,
            'link_loss': link_loss,
            'bag': None if bag is None else Path(bag).absolute(),
            'summary': None if summary is None else Path(summary).absolute(),
        }
        labels: dict[str, str] = {}
        extra_wait: list[str] = list(wait_for)
        passed: list[NodeParam] = []
        for item in params:
            param = NodeParam.parse(item) if isinstance(item, str) else item
            param.check()
            target = _OPTION_PARAMETERS.get((param.role, param.name))
            if target is None:
                passed.append(param)
                continue
            name, option = target
            label = f'--param {param.text!r}'
            if name == 'wait_for':
                extra_wait += _node_names(param.value, label)
                continue
            if options[name] is not None:
                raise ParameterError(f'{label}: {param.name} is already set by {option}')
            options[name] = _convert(name, param.value, label)
            labels[name] = label
        if record and options['bag'] is None:
            stamp = time.strftime('%Y%m%d-%H%M%S', time.localtime(now))
            options['bag'] = base / 'bags' / f'{loaded.name}-{stamp}'
        bag_path = options['bag']
        if record and isinstance(bag_path, Path) and bag_path.exists():
            label = labels.get('bag', '--bag')
            raise ParameterError(
                f'{_given(label, str(bag_path))}: the bag directory already exists'
            )
        return cls(
            scenario_path=path,
            scenario=loaded,
            lockstep=lockstep,
            record=record,
            logs=None if logs is None else Path(logs).absolute(),
            params=tuple(passed),
            executor=executor,
            wait_for=tuple(dict.fromkeys(extra_wait)),
            view=view,
            robots_per_process=robots_per_process,
            discovery=_discovery(discovery),
            run_id=_run_id(run_id),
            labels=labels,
            **options,  # type: ignore[arg-type]
        )

    def sim_wait_list(self) -> tuple[str, ...]:
        """Full names of the nodes the simulator waits for before it starts the run."""
        names = ['/virtual_center', *(f'/robot{i}/controller' for i in self.robot_ids)]
        if self.record:
            names.append('/recorder')
        if self.view:
            names += ['/observer', '/viewer']
        return tuple(dict.fromkeys([*names, *self.wait_for]))


def resolve_scenario(scenario: str | Path, root: Path) -> Path:
    """An existing scenario file: ``scenario`` itself, else ``config/<scenario>[.yaml]``."""
    given = Path(scenario)
    for candidate in (given, root / 'config' / given, root / 'config' / f'{scenario}.yaml'):
        if candidate.is_file():
            return candidate.resolve()
    raise ParameterError(f'scenario {str(scenario)!r}: no such file (nor under config/)')


def ros_value(value: bool | int | float | str | Sequence[str]) -> str:
    """``value`` as a ROS ``-p`` argument parses it back (a float always has a point)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        if 'e' in text and '.' not in text:
            mantissa, exponent = text.split('e')
            text = f'{mantissa}.0e{exponent}'
        return text
    if isinstance(value, str):
        return value
    return '[' + ','.join(value) + ']'


def processes(
    spec: StackSpec,
    install: Path | None = None,
    controllers: Sequence[Sequence[int]] | None = None,
) -> tuple[ProcessSpec, ...]:
    """The processes of ``spec`` in start order (the recorder first, the simulator last).

    ``controllers``: the robots of each controller process (default
    :func:`controller_groups`; the per-node script chooses its own).
    """
    lib = repository_root() / 'install' if install is None else install
    # Validated once, here: the digest lets every node skip the expensive checks.
    scenario = (
        '-p',
        f'scenario:={spec.scenario_path}',
        '-p',
        f'scenario_digest:={spec.scenario.digest}',
    )
    sim_time = ('-p', 'use_sim_time:=true')
    run_id = ('-p', f'run_id:={spec.run_id}') if spec.run_id else ()
    env = (('FORMATION_EXECUTOR', spec.executor),) if spec.executor else ()

    def make(
        name: str,
        role: str,
        args: Sequence[str],
        terminal: bool = False,
        head: Sequence[str] = (),
    ) -> ProcessSpec:
        """``head``: the executable and its arguments before ``--ros-args`` (default the
        role's executable)."""
        extra = [a for p in spec.params if p.role == role for a in ('-p', f'{p.name}:={p.value}')]
        # Only a node that declares run_id gets it (the others refuse unknown parameters).
        ids = run_id if 'run_id' in ROLES[role].parameters else ()
        return ProcessSpec(
            name=name,
            role=role,
            argv=(
                *(head or [str(ROLES[role].executable_path(lib))]),
                '--ros-args',
                *args,
                *ids,
                *extra,
            ),
            env=(*env, *spec.discovery.env(role)),
            log=None if spec.logs is None else spec.logs / f'{name}.log',
            terminal=terminal,
        )

    def p(name: str, value: bool | int | float | str | Sequence[str] | Path | None) -> list[str]:
        if value is None:
            return []
        return ['-p', f'{name}:={ros_value(str(value) if isinstance(value, Path) else value)}']

    def real(value: float | None) -> float | None:  # an int given as --param is a double
        return None if value is None else float(value)

    out = []
    if spec.discovery.start:
        out.append(discovery_server_process(spec))
    if spec.record:
        out.append(make('recorder', 'recorder', [*scenario, *p('output', spec.bag), *sim_time]))
    if spec.view:
        out.append(make('observer', 'observer', [*scenario, *sim_time]))
        out.append(make('viewer', 'viewer', []))
    out.append(make('virtual_center', 'virtual_center', [*scenario, *sim_time]))
    controller_args = [
        *sim_time, *p('lockstep', spec.lockstep), *p('v_max', real(spec.v_max)),
        *p('omega_max', real(spec.omega_max)), *p('link_delay_steps', spec.link_delay),
        *p('link_loss', real(spec.link_loss)),
    ]  # fmt: skip
    for ids in controller_groups(spec) if controllers is None else controllers:
        if len(ids) == 1:
            i = ids[0]
            args = ['-r', f'__ns:=/robot{i}', *scenario, *p('robot_id', i), *controller_args]
            out.append(make(f'controller{i}', 'controller', args))
            continue
        # Several nodes: namespace and robot_id per node (a -r or -p would reach them all).
        executable = ROLES['controller'].executable_path(lib).with_name(GROUP_EXECUTABLE)
        head = (str(executable), *(str(i) for i in ids))
        name = f'controllers{ids[0]}-{ids[-1]}'
        out.append(make(name, 'controller', [*scenario, *controller_args], head=head))
    rate = 0.0 if spec.rate is None and spec.lockstep else real(spec.rate)
    args = [
        *scenario, *p('lockstep', spec.lockstep), *p('duration', real(spec.duration)),
        *p('real_time_factor', rate), *p('wait_for_nodes', spec.sim_wait_list()),
        *p('summary', spec.summary),
    ]  # fmt: skip
    out.append(make('sim', 'sim', args, terminal=True))
    return tuple(out)


def new_run_id() -> int:
    """A random run id, 1..MAX_RUN_ID (never 0, which means none)."""
    return secrets.randbelow(MAX_RUN_ID) + 1


def _run_id(value: int | None) -> int:
    """``value`` checked as a ``--run-id`` (None: 0, no run id)."""
    if value is None:
        return 0
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_RUN_ID:
        raise ParameterError(
            f'--run-id {shorten(value)}: must be a whole number in 1..{MAX_RUN_ID} '
            '(unsigned 32-bit; 0 would mean no run id)'
        )
    return value


def _discovery(value: Discovery | str | None) -> Discovery:
    if isinstance(value, Discovery):
        return value
    return Discovery() if value is None else Discovery.parse(value)


def controller_groups(spec: StackSpec) -> tuple[tuple[int, ...], ...]:
    """The robots of each controller process, in scenario order (``robots_per_process`` each,
    the last one the rest)."""
    ids, k = spec.robot_ids, spec.robots_per_process
    return tuple(ids[start : start + k] for start in range(0, len(ids), k))


def discovery_server_process(spec: StackSpec) -> ProcessSpec:
    """The Fast DDS Discovery Server of ``spec.discovery`` (server id 0), as a process.

    It ships in the venv's bin/ with the ROS wheels (the launcher's interpreter has the library
    path the wheels need, and passes it on).
    """
    discovery = spec.discovery
    executable = Path(sys.prefix) / 'bin' / 'fast-discovery-server'
    return ProcessSpec(
        name='discovery_server',
        role=DISCOVERY_ROLE,
        argv=(str(executable), '-i', '0', '-l', discovery.host, '-p', str(discovery.port)),
        log=None if spec.logs is None else spec.logs / 'discovery_server.log',
        ready=_SERVER_READY,
    )


# -- option checks ---------------------------------------------------------------------------
def _option(name: str) -> str:
    return {
        'wait_for': '--param sim:wait_for_nodes',
        'summary': '--param sim:summary',
    }.get(name, '--' + name.replace('_', '-'))


def _given(label: str, value: object) -> str:
    """``--duration 5``, or the ``--param`` text (which holds the value) as it was given."""
    return label if label.startswith('--param') else f'{label} {shorten(value)}'


def _number(value: object, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f'{_given(label, value)}: not a number')
    return float(value)


def _finite_at_least_zero(value: object, label: str) -> float:
    number = _number(value, label)
    if not (math.isfinite(number) and number >= 0.0):
        raise ParameterError(f'{_given(label, value)}: must be a finite number >= 0')
    return number


def _check_duration(spec: StackSpec, label: str) -> None:
    if spec.duration is None:
        return
    duration = _number(spec.duration, label)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ParameterError(f'{_given(label, duration)}: must be a finite number > 0 s')
    if duration > spec.scenario.duration:
        raise ParameterError(
            f'{_given(label, duration)}: longer than the scenario {spec.scenario.name!r} '
            f'({spec.scenario.duration:g} s), over which its trajectories are validated; '
            "lengthen the scenario's duration instead"
        )


def _check_rate(spec: StackSpec, label: str) -> None:
    if spec.rate is None:
        return
    rate = _finite_at_least_zero(spec.rate, label)
    if rate == 0.0 and not spec.lockstep:
        raise ParameterError(
            f'{_given(label, rate)}: must be > 0 in real time (0 = as fast as possible is '
            'lockstep only)'
        )


def _check_limit(name: str) -> Callable[[StackSpec, str], None]:
    def check(spec: StackSpec, label: str) -> None:
        value = getattr(spec, name)
        if value is not None:
            _finite_at_least_zero(value, label)

    return check


def _check_link_delay(spec: StackSpec, label: str) -> None:
    value = spec.link_delay
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ParameterError(f'{_given(label, value)}: must be a whole number of steps >= 0')


def _check_link_loss(spec: StackSpec, label: str) -> None:
    if spec.link_loss is None:
        return
    loss = _number(spec.link_loss, label)
    if not 0.0 <= loss < 1.0:
        raise ParameterError(f'{_given(label, loss)}: must be in [0, 1)')


def _check_bag(spec: StackSpec, label: str) -> None:
    if spec.record and spec.bag is None:
        raise ParameterError('record is set but no bag directory is given')
    if not spec.record and spec.bag is not None:
        raise ParameterError(f'{_given(label, str(spec.bag))}: given with --no-record')


def _check_executor(spec: StackSpec, label: str) -> None:
    if spec.executor is not None and spec.executor not in EXECUTORS:
        raise ParameterError(
            f'{_given(label, spec.executor)}: unknown executor (choose {", ".join(EXECUTORS)})'
        )


def _check_robots_per_process(spec: StackSpec, label: str) -> None:
    k = spec.robots_per_process
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ParameterError(f'{_given(label, k)}: must be a whole number of robots >= 1')


def _check_run_id(spec: StackSpec, label: str) -> None:
    if spec.run_id != 0:
        _run_id(spec.run_id)


def _check_wait_for(spec: StackSpec, label: str) -> None:
    for name in spec.wait_for:
        if not name.startswith('/'):
            raise ParameterError(f'{label}: node name {name!r} must be a full name (/...)')


def _node_names(value: str, label: str) -> list[str]:
    try:
        names = yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise ParameterError(f'{label}: not a list of node names ({err})') from err
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ParameterError(f'{label}: give a list of node names, e.g. [/a, /b]')
    return [n for n in names if n]


def _convert(name: str, value: str, label: str) -> object:
    """The option value a ``--param`` text stands for (checked later, as the option is)."""
    if name in ('bag', 'summary'):
        if not value:
            raise ParameterError(f'{label}: empty path')
        return Path(value).absolute()
    try:
        return yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise ParameterError(f'{label}: cannot parse {shorten(value)} ({err})') from err


_CHECKS: Mapping[str, Callable[[StackSpec, str], None]] = {
    'duration': _check_duration,
    'rate': _check_rate,
    'v_max': _check_limit('v_max'),
    'omega_max': _check_limit('omega_max'),
    'link_delay': _check_link_delay,
    'link_loss': _check_link_loss,
    'bag': _check_bag,
    'executor': _check_executor,
    'wait_for': _check_wait_for,
    'robots_per_process': _check_robots_per_process,
    'run_id': _check_run_id,
}
