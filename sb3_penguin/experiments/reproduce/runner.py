"""Run a grid of :class:`~sb3_penguin.experiments.reproduce.presets.Run` resumably, on a process pool or on Ray.

Layout of a results folder ``<out>``:

- ``runs/<condition>/<model>/<seed>/``: finished runs only (``model.zip``, ``config.yml`` with
  the resolved hyperparameters, versions and git commit, ``cell.yml`` with the grid cell,
  ``monitor.csv``, ``progress.csv``, tensorboard events). With ``keep_models="seed0"`` only seed
  0's ``model.zip`` of each cell is kept: the others are replaced by ``model_removed.json``
  (:data:`MODEL_RECORD`: the model's SHA-256 and every diagnostic that needs the model,
  computed before it was deleted);
- ``staging/<condition>/<model>/<seed>/``: runs in progress. A run trains here and is renamed
  into ``runs/`` (an atomic rename on one filesystem) only once :func:`~sb3_penguin.experiments.train.train`
  has returned normally;
- ``incomplete/<condition>/<model>/<seed>-<time>/``: what an interrupted or failed run left
  behind, moved aside (never deleted) before the run restarts;
- ``grid.log``: one line per run started, finished, skipped or failed.

A finished run is skipped. A finished run whose cell differs from the requested one (another
budget, say) is never touched: the grid refuses to start and names it. A run recorded in
``<out>/records.jsonl.gz`` (:mod:`~sb3_penguin.experiments.reproduce.records`) is finished too,
whether or not its folder is still there (its raw logs may have left the tree): it is never
retrained, and its cell and hyperparameters are checked from its record.

Scheduling: a run occupies :attr:`~sb3_penguin.experiments.reproduce.presets.Run.cpus` workers
(two for a run with subprocess envs). The local pool starts runs in plan order as workers free
up; a two-CPU run waits for two free workers (the runs behind it wait too, so the order holds).
On Ray each run is a task with ``num_cpus = threads x cpus``.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import time
import traceback
import warnings
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from sb3_penguin.experiments.provenance import git_dirty, imported_at_commit
from sb3_penguin.experiments.reproduce import records as run_records
from sb3_penguin.experiments.reproduce.presets import Run, stored_spec
from sb3_penguin.experiments.run_config import import_symmetry_score
from sb3_penguin.experiments.train import remove_empty_parents

CELL_FILE = "cell.yml"
#: What replaces ``model.zip`` in a run folder whose model was removed (``keep_models``).
MODEL_RECORD = "model_removed.json"
#: How a grid's runs are executed: a local process pool, or one Ray task per run.
EXECUTORS = ("local", "ray")
#: Which trained models a results folder keeps: every one, seed 0's of each cell, or none (the
#: others are replaced by :data:`MODEL_RECORD`, see :func:`remove_model`).
KEEP_MODELS = ("all", "seed0", "none")
#: The Ray cluster to join when ``--ray-address`` is not given (Ray's own variable).
RAY_ADDRESS_VARIABLE = "RAY_ADDRESS"


class Terminated(KeyboardInterrupt):
    """SIGTERM of the grid's own process (which, unlike Ctrl-C, the workers did not receive)."""


class PlanError(RuntimeError):
    """The grid cannot start: missing YAML entries, unknown envs, or conflicting finished runs."""


@dataclass
class RunResult:
    """What happened to one run: ``status`` is ``skipped``, ``done`` or ``failed``."""

    run: Run
    status: str
    seconds: float = 0.0
    message: str = ""


def is_finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that ended normally (model saved, or removed with its
    diagnostics recorded in :data:`MODEL_RECORD`; not interrupted)."""
    config_path = run_dir / "config.yml"
    has_model = (run_dir / "model.zip").is_file() or (run_dir / MODEL_RECORD).is_file()
    if not has_model or not config_path.is_file():
        return False
    try:
        config = yaml.safe_load(config_path.read_text()) or {}
    except yaml.YAMLError:
        return False
    return bool(config.get("finished")) and not config.get("interrupted")


def run_is_finished(run: Run, out: Path, recorded: Mapping[run_records.Key, Any] | None = None) -> bool:
    """Whether ``run`` is finished in the results folder ``out``: its run folder holds a finished run
    (:func:`is_finished`), or ``<out>/records.jsonl.gz`` records it.

    :param recorded: :func:`~sb3_penguin.experiments.reproduce.records.recorded` of ``out``
        (read here when not given).
    """
    if is_finished(run.directory(out)):
        return True
    if recorded is None:
        recorded = run_records.recorded(out)
    return (run.condition, run.model, run.seed) in recorded


def stored_run(run: Run, out: Path, recorded: Mapping[run_records.Key, Any]) -> tuple[dict, dict]:
    """``(cell, config)`` of the finished run of ``run``'s cell: from its run folder (``cell.yml``,
    empty for runs written before it existed, and ``config.yml``), else from its record."""
    run_dir = run.directory(out)
    if is_finished(run_dir):
        cell_path = run_dir / CELL_FILE
        cell = (yaml.safe_load(cell_path.read_text()) or {}) if cell_path.is_file() else {}
        return cell, yaml.safe_load((run_dir / "config.yml").read_text()) or {}
    row = recorded[(run.condition, run.model, run.seed)]
    return dict(row.get("cell") or {}), dict(row.get("config") or {})


def finished_spec_mismatch(run: Run, run_dir: Path) -> str | None:
    """Why the finished run in ``run_dir`` is not ``run`` (None when it is).

    A run without ``cell.yml`` (the learning-check layout) is compared on ``config.yml``'s env,
    policy, seed and budget.
    """
    cell_path = run_dir / CELL_FILE
    cell = (yaml.safe_load(cell_path.read_text()) or {}) if cell_path.is_file() else {}
    return spec_mismatch(run, cell, yaml.safe_load((run_dir / "config.yml").read_text()) or {})


def spec_mismatch(run: Run, cell: Mapping[str, Any], config: Mapping[str, Any]) -> str | None:
    """Why the finished run whose ``cell.yml`` and ``config.yml`` hold ``cell`` and ``config`` is not
    ``run`` (None when it is); without a cell (the learning-check layout), compared on the config's
    env, policy, seed and budget. The cell is read with :func:`~sb3_penguin.experiments.reproduce.presets.stored_spec`."""
    if cell:
        stored = stored_spec(cell)
        stored = {key: stored.get(key) for key in run.spec()}
        wanted = run.spec()
    else:
        stored = {k: config.get(k) for k in ("env_id", "policy", "seed", "n_timesteps")}
        wanted = {"env_id": run.env_id, "policy": run.policy, "seed": run.seed, "n_timesteps": run.steps}
    differences = [
        f"{key}: {stored.get(key)!r} != {value!r}"
        for key, value in wanted.items()
        if stored.get(key) != value
    ]
    return "; ".join(differences) or None


def staging_directory(run: Run, out: Path) -> Path:
    """Where ``run`` trains before it is moved into ``runs/``."""
    return Path(out) / "staging" / run.condition / run.model / str(run.seed)


def move_aside(path: Path, out: Path) -> Path:
    """Move an incomplete run folder to ``<out>/incomplete/...-<time>`` (never delete it)."""
    parts = path.relative_to(out).parts[1:]  # drop "runs" or "staging"
    stamp = time.strftime("%Y%m%d-%H%M%S")
    target = Path(out) / "incomplete" / Path(*parts[:-1]) / f"{parts[-1]}-{stamp}"
    index = 1
    while target.exists():
        index += 1
        target = target.with_name(f"{parts[-1]}-{stamp}-{index}")
    target.parent.mkdir(parents=True, exist_ok=True)
    path.rename(target)
    return target


def keeps_model(seed: int, keep_models: str) -> bool:
    """Whether a run of ``seed`` keeps its ``model.zip`` under the policy ``keep_models`` (:data:`KEEP_MODELS`)."""
    if keep_models not in KEEP_MODELS:
        raise ValueError(f"keep_models must be one of {KEEP_MODELS}, got {keep_models!r}")
    return keep_models == "all" or (keep_models == "seed0" and seed == 0)


def remove_model(
    run_dir: Path,
    condition: str,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    diagnostics: Mapping[str, Any] | None = None,
    reason: str = "",
) -> Path:
    """Replace ``run_dir/model.zip`` by :data:`MODEL_RECORD`: the model's SHA-256 and size, and the
    run's diagnostics (computed from the model first unless given).

    :return: the record's path.
    """
    from sb3_penguin.experiments.reproduce.diagnostics import run_diagnostics

    model_path = Path(run_dir) / "model.zip"
    data = model_path.read_bytes()
    if diagnostics is None:
        diagnostics = run_diagnostics(model_path, condition, env_id, env_kwargs)
    record = {
        "removed": time.strftime("%Y-%m-%d %H:%M:%S"),
        "reason": reason or "keep_models: only seed 0's model of each cell is kept",
        "model_sha256": hashlib.sha256(data).hexdigest(),
        "model_bytes": len(data),
        "diagnostics": dict(diagnostics),
    }
    path = Path(run_dir) / MODEL_RECORD
    path.write_text(json.dumps(record))
    model_path.unlink()
    return path


def execute_run(
    run: Run,
    out: Path | str,
    threads: int = 1,
    config_dir: Path | str | None = None,
    keep_models: str = "all",
    workers: int = 1,
) -> RunResult:
    """Train ``run`` unless it is finished; what a worker process or a Ray task executes.

    :param run: the grid cell.
    :param out: the results folder.
    :param threads: torch threads of this run.
    :param config_dir: the zoo YAML folder (default ``zoo_configs/``).
    :param keep_models: :data:`KEEP_MODELS`; a run that does not keep its model has it replaced
        by :data:`MODEL_RECORD` before it moves into ``runs/`` (if its diagnostics fail, the
        model stays and the message says so).
    :param workers: runs that the grid trains at a time, recorded in ``cell.yml`` (``config.yml``
        records the CPU): both set the run's speed.
    """
    from sb3_penguin.experiments.train import train

    out = Path(out)
    final = run.directory(out)
    if is_finished(final):
        return RunResult(run, "skipped", message=f"finished: {final}")
    if run_is_finished(run, out):
        return RunResult(run, "skipped", message=f"recorded in {out / run_records.RECORDS_FILE}")
    config = run.run_config(threads=threads, config_dir=Path(config_dir) if config_dir else None)
    start = time.time()
    moved = []
    if final.exists():  # a half-finished run written in place (the layout before staging)
        moved.append(move_aside(final, out))
    staging = staging_directory(run, out)
    if staging.exists():
        moved.append(move_aside(staging, out))
    staging.mkdir(parents=True)
    cell = {
        **run.spec(),
        "git_dirty": git_dirty(exclude=out),
        "torch_threads": threads,
        "cpus": run.cpus,
        "workers": workers,
        "host": os.uname().nodename,
    }
    (staging / CELL_FILE).write_text(yaml.safe_dump(cell, sort_keys=False))
    made = train(config=config, log_root=staging, progress_bar=False, verbose=0)
    notes = []
    if not keeps_model(run.seed, keep_models):
        try:
            remove_model(made, run.condition, run.env_id, config.env_kwargs)
            notes.append(f"model removed (keep_models={keep_models}), diagnostics kept in {MODEL_RECORD}")
        except Exception as error:  # noqa: BLE001 - the run is fine; its model stays
            notes.append(f"model kept: its diagnostics failed ({type(error).__name__}: {error})")
    shutil.copy2(staging / CELL_FILE, made / CELL_FILE)
    final.parent.mkdir(parents=True, exist_ok=True)
    made.rename(final)
    (staging / CELL_FILE).unlink()
    remove_empty_parents(made.parent, Path(out))
    if moved:
        notes.append(f"moved aside: {', '.join(map(str, moved))}")
    note = f" ({'; '.join(notes)})" if notes else ""
    return RunResult(run, "done", time.time() - start, f"{final}{note}")


def _start_worker() -> None:
    """Start a pool worker: read the commit of the code it runs, and make SIGINT raise
    KeyboardInterrupt, so that its train() saves the run.

    A grid started in the background (``nohup make reproduce ... &``) inherits SIGINT ignored, and
    Python then installs no handler: the SIGINT that a terminated grid forwards would be lost."""
    imported_at_commit()
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _safe_execute(
    run: Run,
    out: Path | str,
    threads: int,
    config_dir: Path | str | None = None,
    keep_models: str = "all",
    workers: int = 1,
) -> RunResult:
    # Failures come back as results so that one bad cell does not stop the others.
    try:
        return execute_run(run, out, threads, config_dir, keep_models, workers)
    except Exception as error:  # noqa: BLE001 - reported per run, the grid goes on
        return RunResult(run, "failed", message=f"{type(error).__name__}: {error}\n{traceback.format_exc()}")


def check_plan(runs: Sequence[Run], out: Path, config_dir: Path | None = None) -> list[str]:
    """Every reason the grid could not run as asked, found before anything trains.

    Checks that each env ID is registered, that each (model, env) has a zoo YAML entry, that
    dotted ``symmetry_score`` paths import, and that no finished run conflicts with its cell.
    """
    import gymnasium

    import penguin_envs  # noqa: F401 - registers the IDs
    from sb3_penguin.experiments.run_config import CONFIG_DIR, load_hyperparams

    config_dir = config_dir or CONFIG_DIR
    recorded = run_records.recorded(out)
    problems: list[str] = []
    hyperparams: dict[tuple[str, str], dict[str, Any]] = {}
    for env_id in sorted({run.env_id for run in runs}):
        if env_id not in gymnasium.registry:
            problems.append(
                f"{env_id!r} is not a registered Gymnasium ID (is its package imported by penguin_envs?)"
            )
    for policy, env_id in sorted({(run.policy, run.env_id) for run in runs}):
        try:
            hyperparams[policy, env_id] = load_hyperparams(policy, env_id, config_dir)
        except (ValueError, OSError) as error:
            problems.append(f"no hyperparameters for {policy} on {env_id}: {error}")
    for run in runs:
        try:
            import_symmetry_score(dict(run.policy_kwargs))
        except (ImportError, AttributeError) as error:
            problems.append(f"{run.condition}/{run.model}: policy_kwargs do not import: {error}")
        final = run.directory(out)
        if run_is_finished(run, out, recorded):
            cell, config = stored_run(run, out, recorded)
            where = final if is_finished(final) else f"{out / run_records.RECORDS_FILE} ({final})"
            mismatch = spec_mismatch(run, cell, config)
            if mismatch:
                problems.append(
                    f"{where} holds a finished run of another cell ({mismatch}); it is never overwritten: "
                    "use another --out, or move it away yourself"
                )
            elif (run.policy, run.env_id) in hyperparams:
                changed = hyperparameter_mismatch(hyperparams[run.policy, run.env_id], run, config)
                if changed:
                    problems.append(
                        f"{where} was trained with other hyperparameters than {config_dir} now gives ({changed}); "
                        "a grid never mixes them: use another --out"
                    )
    return problems


def hyperparameter_mismatch(
    hyperparams: dict[str, Any], run: Run, run_dir_or_config: Path | Mapping[str, Any]
) -> str | None:
    """Which PPO hyperparameters of the YAML entry ``hyperparams`` the finished run ``run`` did not
    train with (None when it did). ``n_steps`` is left out (a small budget shortens it; the cell
    check compares the budget), and of ``policy_kwargs`` the YAML's own keys that the cell does not
    set: ``config.yml`` records them as a repr.

    :param run_dir_or_config: the run folder, or its ``config.yml`` as read (e.g. from its record).
    """
    from sb3_penguin.experiments.run_config import NON_ALGO_KEYS, parse_policy_kwargs

    if isinstance(run_dir_or_config, Mapping):
        config = run_dir_or_config
    else:
        config = yaml.safe_load((Path(run_dir_or_config) / "config.yml").read_text()) or {}
    recorded = config.get("hyperparams")
    if recorded is None:  # a config.yml without them: nothing to compare
        return None
    changes = [
        f"{key}: {recorded.get(key, 'not set')!r} there, {value!r} now"
        for key, value in hyperparams.items()
        if key not in (*NON_ALGO_KEYS, "n_steps", "policy_kwargs") and recorded.get(key, "not set") != value
    ]
    recorded_policy = str(recorded.get("policy_kwargs", ""))
    changes += [
        f"policy_kwargs {key}={value!r} now, not in {recorded_policy}"
        for key, value in parse_policy_kwargs(hyperparams.get("policy_kwargs")).items()
        if key not in run.policy_kwargs and f"{key!r}: {value!r}" not in recorded_policy
    ]
    return "; ".join(changes) or None


@contextlib.contextmanager
def grid_lock(out: Path) -> Iterator[None]:
    """Hold ``<out>/.lock`` so that two grids never write into one results folder at once."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / ".lock").open("w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as error:
            raise PlanError(f"another grid is writing to {out} (it holds {out / '.lock'})") from error
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@contextlib.contextmanager
def thread_environment(threads: int) -> Iterator[None]:
    """Set the OpenMP/MKL thread variables while the grid runs (restored afterwards).

    Spawned workers inherit them, so torch sees them when it is first imported there; two
    torch processes that each take every core slow each other down several times.
    """
    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: str(threads) for name in THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class _Log:
    def __init__(self, out: Path, total: int) -> None:
        self.path = out / "grid.log"
        self.total = total
        self.count = 0
        self.start = time.time()

    def __call__(self, result: RunResult) -> None:
        self.count += 1
        run = result.run
        first_line = result.message.splitlines()[0] if result.message else ""
        line = (
            f"[{self.count}/{self.total}] {result.status} {run.condition}/{run.model}/{run.seed}"
            f" ({result.seconds:.0f} s) {first_line}"
        )
        print(line, flush=True)
        with self.path.open("a") as handle:
            handle.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {line}\n")
            if result.status == "failed":
                handle.write(result.message + "\n")


def startable(queue: Sequence[Run], free: int, workers: int) -> int:
    """How many runs from the head of ``queue`` start now with ``free`` of ``workers`` workers idle.

    Runs start in plan order; a run needs ``min(run.cpus, workers)`` workers, and one that does
    not fit yet holds back the runs behind it (so the order, and whole seeds, hold).
    """
    count = 0
    for run in queue:
        need = min(run.cpus, workers)
        if need > free:
            break
        free -= need
        count += 1
    return count


def _run_local(
    runs: Sequence[Run],
    out: Path,
    workers: int,
    threads: int,
    log: _Log,
    config_dir: Path | None,
    keep_models: str = "all",
) -> list[RunResult]:
    results: list[RunResult] = []
    if workers <= 1:
        for run in runs:
            result = _safe_execute(run, out, threads, config_dir, keep_models, workers)
            log(result)
            results.append(result)
        return results
    # spawn: workers start clean (no forked torch/OpenMP state) and inherit the thread
    # variables of thread_environment() before they import torch.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker)
    queue = list(runs)
    running: dict[Future, Run] = {}
    free = workers
    try:
        while queue or running:
            # In plan order, as long as the next run's CPUs are free (a two-CPU run waits for both).
            for _ in range(startable(queue, free, workers)):
                run = queue.pop(0)
                running[pool.submit(_safe_execute, run, out, threads, config_dir, keep_models, workers)] = run
                free -= min(run.cpus, workers)
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                run = running.pop(future)
                free += min(run.cpus, workers)
                try:
                    result = future.result()
                except (Exception, SystemExit) as error:  # noqa: BLE001 - a crashed worker, an interrupted run
                    result = RunResult(run, "failed", message=f"worker died: {error!r}")
                log(result)
                results.append(result)
    except KeyboardInterrupt as interrupt:
        print("Interrupted: waiting for the running workers to save their runs...", flush=True)
        if isinstance(interrupt, Terminated):
            # Ctrl-C reaches the workers too (one process group), a SIGTERM of this process does
            # not: forward it as SIGINT so that each train() saves its run as interrupted.
            for process in list(getattr(pool, "_processes", {}).values()):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(process.pid, signal.SIGINT)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return results


def _run_ray(
    runs: Sequence[Run],
    out: Path,
    workers: int,
    threads: int,
    log: _Log,
    address: str | None,
    init_kwargs: dict[str, Any] | None,
    config_dir: Path | None,
    keep_models: str = "all",
) -> list[RunResult]:
    try:
        import ray
    except ImportError as error:
        raise PlanError("--executor ray needs Ray: pip install -e '.[ray]'") from error
    thread_env = {name: str(threads) for name in THREAD_VARIABLES}
    started = False
    address = address or os.environ.get(RAY_ADDRESS_VARIABLE) or None
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "runtime_env": {"env_vars": thread_env},
            "log_to_driver": False,
        }
        if address:
            kwargs["address"] = address
        else:
            # No cluster address: a one-node Ray on this machine with room for `workers` runs.
            kwargs["num_cpus"] = max(workers, max((run.cpus for run in runs), default=1)) * threads
        kwargs.update(init_kwargs or {})
        ray.init(**kwargs)
        started = True
    # Each run is one Ray task; a retried task (lost node) moves its partial run aside itself.
    task = ray.remote(num_cpus=threads, max_retries=1)(_safe_execute)
    config = str(config_dir) if config_dir else None
    # Ray's stubs type a remote function by the first overload its arity fits, here three
    # arguments (the last three of _safe_execute's six have defaults), so they refuse six
    pending = {
        task.options(num_cpus=threads * run.cpus).remote(  # type: ignore[call-arg]
            run, str(out), threads, config, keep_models, workers
        ): run
        for run in runs
    }
    results: list[RunResult] = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            run = pending.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except Exception as error:  # noqa: BLE001 - a lost worker or node
                result = RunResult(run, "failed", message=f"Ray task failed: {error!r}")
            log(result)
            results.append(result)
    except KeyboardInterrupt:
        print("Interrupted: cancelling the Ray tasks (each saves its run as interrupted)...", flush=True)
        for ref in pending:
            ray.cancel(ref)
        raise
    finally:
        if started:
            ray.shutdown()
    return results


def run_grid(
    runs: Sequence[Run],
    out: Path,
    workers: int = 2,
    threads: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    ray_init_kwargs: dict[str, Any] | None = None,
    config_dir: Path | None = None,
    keep_models: str = "all",
    *,
    backend: str | None = None,
) -> list[RunResult]:
    """Run every cell that is not finished yet and return what happened to each.

    :param runs: the cells.
    :param out: the results folder.
    :param workers: runs at a time (local: processes; Ray without an address: CPUs of the
        one-node cluster it starts).
    :param threads: torch threads per run.
    :param executor: :data:`EXECUTORS`: ``"local"`` (process pool) or ``"ray"`` (one Ray task per run).
    :param ray_address: a Ray cluster to join (``"auto"``, ``"ray://host:10001"``); None takes
        ``$RAY_ADDRESS``, and without it starts a one-node Ray here. On a multi-node cluster
        ``out`` must be on storage every node shares.
    :param ray_init_kwargs: extra ``ray.init`` arguments (e.g. a ``runtime_env``).
    :param config_dir: the zoo YAML folder (default ``zoo_configs/``).
    :param keep_models: :data:`KEEP_MODELS`: which finished runs keep ``model.zip``.
    :param backend: deprecated; use ``executor``.
    :raises PlanError: before anything trains, if the plan cannot run.
    :raises ValueError: for an executor not in :data:`EXECUTORS`.
    :raises TypeError: for an ``executor`` other than the default with ``backend``.
    """
    imported_at_commit()  # the code this process and its runs use, before HEAD can move on
    if backend is not None:
        if executor not in ("local", backend):  # "local": the default, not a choice
            raise TypeError(
                f"got executor={executor!r} and backend={backend!r}; backend is deprecated, pass executor only"
            )
        # scripts written against the keyword backend keep working
        warnings.warn("the keyword backend is deprecated; use executor", DeprecationWarning, stacklevel=2)
        executor = backend
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    keeps_model(0, keep_models)  # an unknown policy fails before anything trains
    out = Path(out)
    problems = check_plan(runs, out, config_dir)
    if problems:
        hint = "\n(nothing was trained; fix these, or run a subset with --envs/--models/--seeds)"
        raise PlanError("the grid cannot start:\n  - " + "\n  - ".join(problems) + hint)
    with grid_lock(out), thread_environment(threads):
        (out / "plan.yml").write_text(yaml.safe_dump([run.spec() for run in runs], sort_keys=False))
        recorded = run_records.recorded(out)
        skipped = [
            RunResult(run, "skipped", message="finished")
            for run in runs
            if run_is_finished(run, out, recorded)
        ]
        pending = [run for run in runs if not run_is_finished(run, out, recorded)]
        log = _Log(out, len(runs))
        for result in skipped:
            log(result)
        if not pending:
            return skipped
        if executor == "ray":
            done = _run_ray(
                pending, out, workers, threads, log, ray_address, ray_init_kwargs, config_dir, keep_models
            )
        else:
            done = _run_local(pending, out, workers, threads, log, config_dir, keep_models)
    return skipped + done
