"""The planning worker's process: one :class:`~groundstation.pipeline.PipelineWorker` in it.

The station (and the benches, the campaign's lockstep) start one process with
:func:`start_worker`: spawned, single-threaded BLAS, the worker built by :func:`init_worker`
as the pool's initializer. Jobs go to it as picklable functions of this module:
:func:`run_job` (a plan), :func:`run_tail_job` (the gains and tail of a replan whose head
flies borrowed gains), :func:`check_job` (the preflight's feasibility), and
:func:`groundstation.loop_forecast.run_loop_job` (the loop's fresh forecast), each on
:func:`this_worker`.
"""

import contextlib
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor

from groundstation.config.mission_file import Mission
from groundstation.errors import HookgraspError
from groundstation.pipeline import PipelineWorker
from groundstation.plan_jobs import PlanJob, PlanOutcome, TailOutcome
from groundstation.stages import PipelineError

_worker: PipelineWorker | None = None
"""The worker of this process (:func:`init_worker`); one per worker process."""


def init_worker(mission: Mission, compile_functions: bool = True) -> None:
    """Build this process's :class:`PipelineWorker` (a ``ProcessPoolExecutor`` initializer).

    It runs at the station's own priority: lowered (niceness 10 beside the simulated world),
    it got so small a share of a core beside another CPU-bound process that replans took
    1–4 s instead of about 0.3 s.
    """
    global _worker
    _worker = PipelineWorker(mission, compile_functions)


def this_worker() -> PipelineWorker:
    """This process's worker (:func:`init_worker`)."""
    if _worker is None:
        raise PipelineError("init_worker was not called in this process")
    return _worker


def run_job(job: PlanJob) -> PlanOutcome:
    """Run ``job`` on this process's worker; failures come back as outcomes with a reason."""
    worker = this_worker()
    try:
        return worker.run(job)
    except (HookgraspError, ValueError, ArithmeticError) as error:
        return PlanOutcome(
            job.plan_id, False, f"{type(error).__name__}: {error}", job.start_time, {}
        )


def run_tail_job(plan_id: int) -> TailOutcome:
    """:meth:`PipelineWorker.run_tail` of ``plan_id``; failures come back with a reason."""
    worker = this_worker()
    try:
        return worker.run_tail(plan_id)
    except (HookgraspError, ValueError, ArithmeticError) as error:
        return TailOutcome(plan_id, False, f"{type(error).__name__}: {error}", {})


def check_job(job: PlanJob) -> str | None:
    """:meth:`PipelineWorker.feasibility` on this process's worker."""
    worker = this_worker()
    try:
        return worker.feasibility(job)
    except (HookgraspError, ValueError, ArithmeticError) as error:
        return f"{type(error).__name__}: {error}"


def warm_up() -> float:
    """Touch the worker so that it is built; returns the process's build time of the planner [s]."""
    return this_worker().planner.build_time_s


@contextlib.contextmanager
def _single_threaded_numerics():
    """Let processes started inside have single-threaded BLAS/OpenMP (unless set already).

    The worker runs one solve at a time; on a small machine shared with the real-time
    processes, BLAS thread pools only fight them for the cores.
    """
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    added = [name for name in names if name not in os.environ]
    os.environ.update({name: "1" for name in added})
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


def start_worker(
    mission: Mission, compile_functions: bool = True
) -> tuple[ProcessPoolExecutor, Future]:
    """A one-process pool whose process holds a :class:`PipelineWorker` of ``mission``.

    The process is spawned (not forked: the station runs cflib threads), with
    single-threaded BLAS; the returned future of :func:`warm_up` is done once the planner
    is built there.
    """
    executor = ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=init_worker,
        initargs=(mission, compile_functions),
    )
    with _single_threaded_numerics():  # the process is spawned inside the first submit
        built = executor.submit(warm_up)
    return executor, built


def stop_worker(executor: ProcessPoolExecutor | None) -> None:
    """Shut the worker down without waiting for a plan still being solved."""
    if executor is None:
        return
    processes = list(getattr(executor, "_processes", {}).values())  # no public handle
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
