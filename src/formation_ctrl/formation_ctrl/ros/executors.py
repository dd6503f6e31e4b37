"""A lean single-threaded rclpy executor: one persistent wait set, every ready entity served.

Why: a lockstep step of the stack is three hops across processes (odometry -> tracking errors
-> commands), so each process runs a handful of tiny callbacks per 5 ms step, and profiling
showed about 60 % of a process's time inside rclpy's SingleThreadedExecutor machinery: the wait
set is rebuilt for every callback, with a generator, an ExitStack of handles, can_execute
filtering, a Timer object for the timeout and a Task plus coroutine per callback. A loop that
waits on a wait set of its own and takes messages directly ran the same chain 2-3 times faster
(docs/sources/ros2-jazzy-from-pypi.md, items 12-13). :class:`LeanExecutor` is that
loop made complete:

* one ``_rclpy.WaitSet``, re-created only when the set of entities changes (a node added or
  removed, an entity created or destroyed: rclpy's Node calls :meth:`wake` for each, which
  marks the executor dirty and triggers the base class's guard condition);
* the handles of the waited-on entities are held "in use" from one rebuild to the next (as
  rclpy's ExitStack holds them during one wait), so an entity destroyed meanwhile, even from
  another thread, stays valid until the executor lets go of it at the next rebuild;
* per wait: ``clear_entities``, add the handles, ``wait``, then serve **every** ready entity
  in one round (timers, subscriptions, services, clients, user guard conditions, waitables),
  calling the callbacks directly, without Task, coroutine or generator; then the executor's
  own tasks (:meth:`create_task`, and the done callbacks rclpy schedules through the
  executor). The QoS event handlers (two per publisher and subscription by default, rarely
  ready, and in rmw_fastrtps the dearest entities of a wait: about 1.5 us each per wait) are
  in the wait at least every :data:`EVENT_PERIOD` instead of in every wait, so an event's
  callback may run up to that much later;
* :meth:`spin_until_future_complete` hooks a future's done callback once (not per call) and
  waits with rcl's own timeout (no Timer object per wait).

What is supported (the stack needs: synchronous callbacks on one thread, default callback
groups):

* subscriptions, typed and ``raw=True``, message-only and message + ``MessageInfo`` callbacks;
  one message is taken per ready subscription per round (a flooded topic cannot starve the
  others: the parameter services of a node stay answered);
* timers on any clock (steady, system, ROS time driven by ``/clock``), checked with
  ``is_timer_ready`` before ``call_timer`` as rclpy does (a cancelled timer does not fire);
* services (request taken, callback, response sent), clients (the pending future completed;
  its done callbacks run as executor tasks, as in rclpy), user guard conditions, any
  :class:`~rclpy.waitable.Waitable` (QoS event handlers take a direct path; others go through
  ``is_ready`` / ``take_data`` / ``execute``);
* coroutine callbacks work: a callback returning a coroutine is driven as an rclpy
  :class:`~rclpy.task.Task` of this executor (resumed after every wake-up of the executor,
  not busy-spun as in rclpy); a service's coroutine callback sends its response when it ends;
* callback groups are not consulted: one thread runs every callback to completion, which is
  what both group kinds allow. A coroutine callback that suspends lets other callbacks of a
  mutually exclusive group run meanwhile (rclpy would hold them back);
* shutdown: :meth:`shutdown` (from a callback too) and context shutdown end the current round
  and make the spin methods return (without raising ExternalShutdownException); spin from one
  thread at a time (wake, entity creation and destruction from other threads are safe); a
  spin method called from one of the executor's own callbacks raises RuntimeError (rclpy
  allows nested spinning; nothing in the stack needs it).

An exception raised by a callback propagates out of the spin method, as in rclpy; entities of
the round not served yet stay ready for the next wait (a user guard condition's trigger is
the exception: it is consumed by the wait).
"""

from __future__ import annotations

import inspect
import threading
import time
from collections.abc import Coroutine
from typing import Any

from rclpy.client import Client
from rclpy.context import Context
from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, TimeoutObject
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.task import Future, Task
from rclpy.timer import Timer
from rclpy.waitable import NumberOfEntities, Waitable

__all__ = ['LeanExecutor']

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly
#: Longest time [s] between two waits that include the QoS event handlers (so the longest
#: delay of an event callback behind a busy stream of other work).
EVENT_PERIOD = 0.02
#: The rcl event handle of an EventHandler (a private attribute of rclpy 7.1's EventHandler).
_EVENT_HANDLE = '_EventHandler__event'


async def _await(coroutine: Coroutine[Any, Any, Any]) -> Any:
    return await coroutine


async def _serve_later(service: Service, coroutine: Coroutine[Any, Any, Any], header: Any) -> None:
    service.send_response(await coroutine, header)


def _timeout_ns(timeout_sec: float | TimeoutObject | None) -> int:
    """rcl_wait's timeout [ns] of an rclpy timeout [s] (None or negative: forever)."""
    seconds = timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec
    if seconds is None or seconds < 0:
        return -1
    return int(seconds * 1e9)


class LeanExecutor(Executor):
    """Single-threaded executor on one persistent wait set (see the module docstring)."""

    def __init__(self, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        # Held from round to round (released by _release): the wait set, what was added to
        # it, and what each ready pointer stands for.
        self._ws: Any = None
        self._held: list[Any] = []
        self._adds: list[tuple[Any, Any]] = []
        self._event_adds: list[tuple[Any, Any]] = []
        self._events_due = 0.0  # monotonic time [s] of the next wait that includes the events
        self._subs: dict[int, tuple[Subscription, Any, Any, bool]] = {}
        self._timers: dict[int, tuple[Timer, Any]] = {}
        self._services: dict[int, tuple[Service, Any, Any, Any]] = {}
        self._clients: dict[int, tuple[Client, Any, Any]] = {}
        self._user_guards: dict[int, GuardCondition] = {}
        self._events: list[tuple[EventHandler, Any]] = []
        self._waitables: list[Waitable] = []
        self._ctx: Any = None
        # _dirty: the entities changed (or shutdown): rebuild before the next wait, and check
        # liveness of the rest of a round. _generation counts wake-ups, _live caches the ids
        # of the entities alive at generation _live_generation.
        self._dirty = True
        self._generation = 0
        self._live: set[int] = set()
        self._live_generation = -1
        # Held by the spinning thread for a whole round; wake() from elsewhere lets go of the
        # handles at once only when it can take it (nobody is spinning).
        self._round_lock = threading.Lock()
        self._spinner: int | None = None  # the thread in a round (nested spinning is refused)
        self._hooked: Future | None = None

    # --- entity changes -------------------------------------------------------------------

    def wake(self) -> None:
        """Entities changed (or the run should look at its state): rebuild before waiting."""
        self._dirty = True
        self._generation += 1
        if self._round_lock.acquire(blocking=False):
            try:  # nobody is spinning: let destroyed entities go now
                self._release()
            finally:
                self._round_lock.release()
        super().wake()

    def add_node(self, node: Node) -> bool:
        added = super().add_node(node)
        if added:
            self.wake()
        return added

    def remove_node(self, node: Node) -> None:
        super().remove_node(node)
        self.wake()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._dirty = True
        self._generation += 1
        done = super().shutdown(timeout_sec)
        if self._round_lock.acquire(blocking=False):
            try:  # else a callback of the current round called us: the round releases
                self._release()
            finally:
                self._round_lock.release()
        return done

    def __del__(self) -> None:
        if hasattr(self, '_held'):
            self._release()
        super().__del__()

    def _release(self) -> None:
        """Let go of every held handle (destroying those whose destruction was requested)."""
        held, self._held = self._held, []
        for handle in reversed(held):
            handle.__exit__(None, None, None)
        if self._ws is not None:
            self._ws.destroy_when_not_in_use()
            self._ws = None
        self._adds = []
        self._event_adds = []
        self._subs = {}
        self._timers = {}
        self._services = {}
        self._clients = {}
        self._user_guards = {}
        self._events = []
        self._waitables = []
        self._ctx = None
        self._dirty = True

    def _hold(self, handle: Any) -> bool:
        try:
            handle.__enter__()
        except InvalidHandle:
            return False
        self._held.append(handle)
        return True

    def _rebuild(self) -> None:
        """A new wait set over the entities of the executor's nodes (the handles held)."""
        self._release()
        self._dirty = False
        with self._nodes_lock:
            nodes = list(self._nodes)
        count = NumberOfEntities()
        hold = self._hold
        for node in nodes:
            for sub in node.subscriptions:
                if hold(sub.handle):
                    self._subs[sub.handle.pointer] = (sub, sub.handle, sub.msg_type, sub.raw)
            for tmr in node.timers:
                if hold(tmr.handle):
                    self._timers[tmr.handle.pointer] = (tmr, tmr.handle)
            for srv in node.services:
                if hold(srv.handle):
                    types: Any = srv.srv_type
                    entry = (srv, srv.handle, types.Request, types.Response)
                    self._services[srv.handle.pointer] = entry
            for cli in node.clients:
                if hold(cli.handle):
                    types = cli.srv_type
                    self._clients[cli.handle.pointer] = (cli, cli.handle, types.Response)
            for gc in node.guards:
                if hold(gc.handle):
                    self._user_guards[gc.handle.pointer] = gc
            for wt in node.waitables:
                if type(wt) is EventHandler and hasattr(wt, _EVENT_HANDLE):
                    event = getattr(wt, _EVENT_HANDLE)
                    if hold(event):
                        self._events.append((wt, event))
                elif hold(wt):
                    self._waitables.append(wt)
                    count += wt.get_num_entities()
        assert self._guard is not None and self._sigint_gc is not None
        own_guards = (self._guard.handle, self._sigint_gc.handle)
        ctx = self._context.handle
        if ctx is None or not hold(ctx):  # the context is gone: nothing to wait on
            self._dirty = True
            return
        self._ctx = ctx
        self._ws = ws = _rclpy.WaitSet(
            count.num_subscriptions + len(self._subs),
            count.num_guard_conditions + len(self._user_guards) + len(own_guards),
            count.num_timers + len(self._timers),
            count.num_clients + len(self._clients),
            count.num_services + len(self._services),
            count.num_events + len(self._events),
            ctx,
        )
        # The events go in before the waitables' (the i-th event added has index i).
        self._event_adds = [(ws.add_event, h) for _, h in self._events]
        self._adds = [
            *((ws.add_subscription, e[1]) for e in self._subs.values()),
            *((ws.add_timer, e[1]) for e in self._timers.values()),
            *((ws.add_service, e[1]) for e in self._services.values()),
            *((ws.add_client, e[1]) for e in self._clients.values()),
            *((ws.add_guard_condition, gc.handle) for gc in self._user_guards.values()),
            *((ws.add_guard_condition, h) for h in own_guards),
        ]

    def _gone(self, entity: object) -> bool:
        """After a wake-up in this round: is ``entity`` no longer served (or are we stopping)?"""
        if self._is_shutdown or self._ctx is None or not self._ctx.ok():
            return True
        if self._live_generation != self._generation:
            self._live_generation = self._generation
            with self._nodes_lock:
                nodes = list(self._nodes)
            self._live = {
                id(e)
                for n in nodes
                for group in (n.subscriptions, n.timers, n.services, n.clients, n.guards)
                for e in group
            } | {id(w) for n in nodes for w in n.waitables}
        return id(entity) not in self._live

    # --- spinning -------------------------------------------------------------------------

    def spin(self) -> None:
        if not self._context.ok():
            return
        while not self._is_shutdown:
            self._round(-1)
            if self._dirty and not self._context.ok():
                return

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and serve every ready entity once."""
        if self._context.ok() and not self._is_shutdown:
            self._round(_timeout_ns(timeout_sec))

    def spin_once_until_future_complete(
        self, future: Future, timeout_sec: float | TimeoutObject | None = None
    ) -> None:
        self._hook(future)
        if not future.done() and self._context.ok() and not self._is_shutdown:
            self._round(_timeout_ns(timeout_sec))

    def spin_until_future_complete(self, future: Future, timeout_sec: float | None = None) -> None:
        """Serve callbacks until ``future`` is done, the timeout expires or shutdown."""
        self._hook(future)
        if not self._context.ok():
            return
        if timeout_sec is None or timeout_sec < 0:
            while not future.done() and not future.cancelled() and not self._is_shutdown:
                self._round(-1)
                if self._dirty and not self._context.ok():
                    return
            return
        end = time.monotonic() + timeout_sec
        left = timeout_sec
        while not future.done() and not future.cancelled() and not self._is_shutdown:
            self._round(int(left * 1e9))
            if self._dirty and not self._context.ok():
                return
            left = end - time.monotonic()
            if left <= 0.0:
                return

    def _hook(self, future: Future) -> None:
        """Have ``future`` wake the wait when it completes (once per future, not per call)."""
        if future is not self._hooked:
            self._hooked = future
            future.add_done_callback(self._future_done)

    def _future_done(self, _: Future) -> None:
        guard = self._guard
        if guard is not None:
            try:
                guard.trigger()
            except InvalidHandle:
                pass

    def _round(self, timeout_ns: int) -> None:
        """Run ready tasks, wait up to ``timeout_ns`` [ns] (-1: forever), serve what is ready."""
        me = threading.get_ident()
        if self._spinner == me:
            raise RuntimeError('LeanExecutor: spin called from one of its own callbacks')
        with self._round_lock:
            self._spinner = me
            try:
                if self._tasks:
                    self._run_tasks()
                    if self._is_shutdown:
                        return
                if self._dirty or self._ws is None:
                    self._rebuild()
                    if self._ws is None:  # the context is gone
                        return
                again = self._wait_and_serve(self._ws, timeout_ns)
                while again is not None:
                    again = self._wait_and_serve(self._ws, again)
            finally:
                self._spinner = None
                if self._is_shutdown:
                    self._release()

    def _wait_and_serve(self, ws: Any, timeout_ns: int) -> int | None:
        """One wait and its dispatch; the time left [ns] if it only waited out the events' period.

        The QoS event handlers (two per publisher and subscription, rarely ready, each costing
        rmw_fastrtps about 1.5 us per wait) are in the wait set only when EVENT_PERIOD has
        passed since the last time; a wait without them lasts at most until then, and if it
        ends so with nothing ready, the caller waits again with them for the rest of the time.
        """
        ws.clear_entities()
        for add, handle in self._adds:
            add(handle)
        with_events = True
        wait_ns = timeout_ns
        if self._event_adds:
            now = time.monotonic()
            if now >= self._events_due:
                self._events_due = now + EVENT_PERIOD
                for add, handle in self._event_adds:
                    add(handle)
            else:
                with_events = False
                cap = int((self._events_due - now) * 1e9) + 1
                if timeout_ns < 0 or timeout_ns > cap:
                    wait_ns = cap
        for wt in self._waitables:
            wt.add_to_wait_set(ws)
        ws.wait(wait_ns)
        if self._is_shutdown:
            return None
        if not self._ctx.ok():  # shut down, maybe by rclpy's signal handler
            self._dirty = True
            return None
        if self._dispatch(ws, with_events) or wait_ns == timeout_ns:
            return None
        if ws.get_ready_entities('guard_condition'):  # woken: let the caller look at its state
            return None
        return -1 if timeout_ns < 0 else max(0, timeout_ns - wait_ns)

    def _dispatch(self, ws: Any, with_events: bool) -> int:
        """Serve every entity the wait found ready (each once); how many were ready."""
        found = 0
        ready = ws.get_ready_entities
        if self._timers:
            ready_timers = ready('timer')
            found += len(ready_timers)
            for ptr in ready_timers:
                tentry = self._timers.get(ptr)
                if tentry is None:
                    continue
                tmr, thandle = tentry
                if self._dirty and self._gone(tmr):
                    continue
                if not thandle.is_timer_ready():  # a cancelled timer (rclpy does the same)
                    continue
                thandle.call_timer()
                callback = tmr.callback
                if callback is not None:
                    self._after(callback())
        if self._subs:
            ready_subscriptions = ready('subscription')
            found += len(ready_subscriptions)
            for ptr in ready_subscriptions:
                sentry = self._subs.get(ptr)
                if sentry is None:
                    continue
                sub, shandle, msg_type, raw = sentry
                if self._dirty and self._gone(sub):
                    continue
                taken = shandle.take_message(msg_type, raw)
                if taken is None:
                    continue
                if sub._callback_type is _MESSAGE_ONLY:
                    self._after(sub.callback(taken[0]))
                else:
                    self._after(sub.callback(taken[0], taken[1]))
        if self._services:
            ready_services = ready('service')
            found += len(ready_services)
            for ptr in ready_services:
                ventry = self._services.get(ptr)
                if ventry is None:
                    continue
                srv, vhandle, request_type, response_type = ventry
                if self._dirty and self._gone(srv):
                    continue
                request, header = vhandle.service_take_request(request_type)
                if header is None:
                    continue
                response = srv.callback(request, response_type())
                if inspect.iscoroutine(response):
                    self._spawn(_serve_later(srv, response, header))
                else:
                    srv.send_response(response, header)
        if self._clients:
            ready_clients = ready('client')
            found += len(ready_clients)
            for ptr in ready_clients:
                centry = self._clients.get(ptr)
                if centry is None:
                    continue
                cli, chandle, response_type = centry
                if self._dirty and self._gone(cli):
                    continue
                header, response = chandle.take_response(response_type)
                if header is None:
                    continue
                try:
                    future = cli.get_pending_request(header.request_id.sequence_number)
                except KeyError:  # the request was cancelled
                    continue
                future._set_executor(self)
                future.set_result(response)
        if self._user_guards:
            ready_guards = ready('guard_condition')
            found += len(ready_guards)
            for ptr in ready_guards:
                gc = self._user_guards.get(ptr)
                if gc is None or (self._dirty and self._gone(gc)):
                    continue
                if gc.callback is not None:
                    self._after(gc.callback())
        if with_events and self._events:
            is_ready = ws.is_ready
            for index, (handler, ehandle) in enumerate(self._events):
                if not is_ready('event', index) or (self._dirty and self._gone(handler)):
                    continue
                found += 1
                data = ehandle.take_event()
                if data:
                    self._after(handler.callback(data))
        for wt in self._waitables:
            if (self._dirty and self._gone(wt)) or not wt.is_ready(ws):
                continue
            found += 1
            try:
                data = wt.take_data()
            except InvalidHandle:
                continue
            for future in wt._futures:
                future._set_executor(self)
            self._spawn(wt.execute(data))
        return found

    # --- tasks ----------------------------------------------------------------------------

    def _after(self, result: object) -> None:
        """A callback returned ``result``: drive it if it is a coroutine."""
        if result is not None and inspect.iscoroutine(result):
            self._spawn(result)

    def _spawn(self, coroutine: Coroutine[Any, Any, Any]) -> None:
        """Run ``coroutine`` as a task of this executor: now, and after wake-ups until done."""
        task = Task(_await, (coroutine,), executor=self)
        task()
        if task.done():
            exception = task.exception()
            if exception is not None:
                raise exception
        else:
            with self._tasks_lock:
                self._tasks.append((task, None, None))

    def _run_tasks(self) -> None:
        """Run (or resume) every pending task once, oldest first; keep those not done."""
        with self._tasks_lock:
            tasks, self._tasks = self._tasks, []
        keep = []
        try:
            while tasks:
                entry = tasks.pop(0)
                task = entry[0]
                if task.done() or task.cancelled():
                    continue
                task()
                if not task.done():
                    keep.append(entry)
                elif (exception := task.exception()) is not None:
                    raise exception
        finally:
            if keep or tasks:
                with self._tasks_lock:
                    self._tasks[:0] = keep + tasks
