"""Where a plant's compiled periods run: in the caller's thread, or on a thread of their own.

A plant hands its execution strategy each compiled plan (:class:`CompiledPlans`) to run.
:class:`InThread` runs it at once. :class:`BackgroundThread` hands it to the plant's
:class:`medusa_sim.vehicle.native_step.PhysicsThread` and returns, so that the caller computes
meanwhile (the next period's commands, which act only after the thrusters' delay); the plant
waits for it when anything of its state is next read or changed. Both make the same calls on the
same data in the same order: the strategy changes when the physics runs, never what it computes.

The strategy is chosen where a run is built (a plant's ``execution``, passed down from
:func:`medusa_sim.sim.scenario.simulate`): a process that runs one run per core (a campaign's or
a sweep's pool worker) asks for :class:`InThread`, since the physics thread would take a second
core from the next worker. This module imports no MuJoCo, so that a pool's parent can name a
strategy without it; the kernel is imported when a plan first runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from medusa_sim.vehicle.compiled_plans import CompiledPlans, Plan
    from medusa_sim.vehicle.native_step import PhysicsThread


class Execution(Protocol):
    """How a plant's compiled periods run (one object per plant)."""

    @property
    def in_flight(self) -> bool:
        """A period handed over has not been waited for."""

    def run(self, plans: CompiledPlans, plan: Plan) -> int | None:
        """Run a plan: the kernel's result (``native_step.FINITE`` or the diverged row), or None
        when it runs on in the background (:meth:`wait` gives its result)."""

    def wait(self) -> int | None:
        """The result of the period in flight once it has ended (None: none was in flight)."""

    def close(self) -> None:
        """End what the strategy started (a period in flight is waited for first)."""


#: What a plant is given: a strategy's class (or any callable making one), called once per plant.
ExecutionFactory = Callable[[], Execution]


def run_here(plans: CompiledPlans, plan: Plan) -> int:
    """Run a plan in the caller's thread, the passive callback installed around it."""
    from medusa_sim.vehicle.native_step import run_pieces
    from medusa_sim.vehicle.passive import installed

    with installed():
        return run_pieces(*plans.arguments(plan))


class InThread:
    """Every period runs at once, in the caller's thread."""

    in_flight = False

    def run(self, plans: CompiledPlans, plan: Plan) -> int:
        """Run the plan now; its result."""
        return run_here(plans, plan)

    def wait(self) -> None:
        """Nothing is ever in flight."""

    def close(self) -> None:
        """Nothing to end."""


class BackgroundThread:
    """Periods run on the plant's own physics thread while the caller goes on.

    The thread is started with the first period, where one can help (two cores and POSIX
    semaphores: :func:`medusa_sim.vehicle.native_step.threads_available`, looked at then, once:
    a plant that found none runs every period at once, as :class:`InThread` runs them). A signal (Ctrl-C) during
    :meth:`wait` leaves the period in flight: the next wait, or the close, takes its end.

    Attributes:
        thread: the physics thread, once started.
    """

    def __init__(self) -> None:
        self.thread: PhysicsThread | None = None
        self._in_flight = False
        self._no_thread_helps = False  # the first period found that none can help here

    @property
    def in_flight(self) -> bool:
        """A period handed to the thread has not been waited for."""
        return self._in_flight

    def run(self, plans: CompiledPlans, plan: Plan) -> int | None:
        """Hand the plan to the thread (None), or run it now where no thread helps (its
        result). The period is in flight before the thread is handed it, so that nothing reads
        or changes the state while the thread runs, even after a signal."""
        if not self._thread_ready(plans):
            return run_here(plans, plan)
        self._in_flight = True
        self.thread.start(plan.n_pieces, plan.buffer)
        return None

    def wait(self) -> int | None:
        """Wait for the period in flight; its result (None if none is in flight)."""
        if not self._in_flight:
            return None
        result = self.thread.wait()  # a signal here leaves the period in flight, to be waited for again
        self._in_flight = False
        return result

    def close(self) -> None:
        """End the thread (its period in flight, if any, is finished first; also done when the
        strategy is collected)."""
        try:
            self.wait()
        finally:
            self._in_flight = False
            if self.thread is not None:
                self.thread.close()
                self.thread = None

    def _thread_ready(self, plans: CompiledPlans) -> bool:
        """The thread is there, started now if there was none and one can help here."""
        if self.thread is not None and self.thread.alive:
            return True
        if self._no_thread_helps:
            return False
        from medusa_sim.vehicle.native_step import PhysicsThread, threads_available

        if not threads_available():
            self._no_thread_helps = True
            return False
        self.thread = PhysicsThread(plans.operands, keep=plans.keep)
        return True
