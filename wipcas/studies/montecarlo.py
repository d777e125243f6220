"""``wipcas mc``: a Monte Carlo study of one scenario, on any backend.

    spec = study_spec(scenario, n=..., seed=...)      # the scenario's [montecarlo], overridden
    batch, points = plan(scenario, spec)              # run i: sample_point(spec, scenario, i)
    rows = run_points(batch, points, backend)         # one row of runs.csv per run
    summary = summarise(rows, wall_time_s, backend.name)

The rows depend only on (scenario, spec): not on the backend, the number of
workers or the chunking.  ``export_scenario`` gives one run as a plain scenario file
that ``wipcas sim`` reproduces.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace

from wipcas.base.errors import UsageError
from wipcas.studies.backends import WorkersLost, chunks
from wipcas.studies.batch import Batch, run_chunk
from wipcas.studies.spec import MonteCarloSpec
from wipcas.studies.sampling import RunPoint, sample_point, sample_points
from wipcas.sim.scenario import Scenario


def study_spec(scenario: Scenario, n: int | None = None, seed: int | None = None) -> MonteCarloSpec:
    """The scenario's ``[montecarlo]`` spec (defaults if it has none), with the
    command line's ``n`` and ``seed`` (validated: UsageError naming --n / --seed)."""
    spec = scenario.montecarlo or MonteCarloSpec()
    for flag, v in (("--n", n), ("--seed", seed)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < (1 if flag == "--n" else 0)):
            raise UsageError(f"{flag} = {v!r}: must be an integer >= {1 if flag == '--n' else 0}")
    try:
        return spec.with_run_count(n, seed)
    except ValueError as err:
        raise UsageError(str(err).replace("montecarlo.n", "--n").replace("montecarlo.seed", "--seed")) from None


def make_batch(scenario: Scenario, spec: MonteCarloSpec) -> Batch:
    """The batch of a study: the scenario with the study's torque limit and sensor noise."""
    return Batch(scenario, torque_limit=spec.torque_limit, noise=spec.sensor_noise)


def plan(scenario: Scenario, spec: MonteCarloSpec) -> tuple[Batch, list[RunPoint]]:
    """The batch and its points; the first run's scenario is built here, so that a spec
    that cannot make a valid scenario (e.g. a noise rate against the rk step) fails
    before any work is sent out."""
    batch, points = make_batch(scenario, spec), sample_points(spec, scenario)
    try:
        batch.scenario(points[0])
    except ValueError as err:
        raise UsageError(f"[montecarlo] with this scenario: {err}") from None
    return batch, points


def export_scenario(scenario: Scenario, spec: MonteCarloSpec, k: int) -> Scenario:
    """Run ``k`` of the study as a plain scenario (sampled values, noise seed, the batch's
    integrator settings); ``wipcas sim`` on it reproduces row ``k`` of runs.csv.  A ``k``
    outside the study is a UsageError naming --export-run."""
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < spec.n:
        raise UsageError(f"--export-run = {k!r}: must be a run index with 0 <= K < n = {spec.n}")
    sc = make_batch(scenario, spec).scenario(sample_point(spec, scenario, k))
    return replace(sc, name=f"{scenario.name}_run{k}")


class Progress:
    """A tqdm bar on stderr when it is a terminal (and not --quiet); otherwise silent."""

    def __init__(self, total: int, quiet: bool, desc: str):
        self.bar = None
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm
            tqdm.monitor_interval = 0   # no monitor thread: the local backend forks
            self.bar = tqdm(total=total, desc=desc, unit="run", file=sys.stderr)

    def __call__(self, n_done: int) -> None:
        if self.bar is not None:
            self.bar.update(n_done)

    def close(self) -> None:
        """Close the bar (if any)."""
        if self.bar is not None:
            self.bar.close()


class PartialStudy(WorkersLost):
    """The backend lost its workers or scheduler (:class:`wipcas.studies.backends.WorkersLost`):
    ``rows`` are the runs that finished (in run order), ``n_planned`` the study's size,
    ``wall_time_s`` the time until it stopped.  The study commands write them as a
    *partial* study and exit 69."""

    def __init__(self, message: str, rows: list[dict], n_planned: int, wall_time_s: float = 0.0):
        super().__init__(message, rows)
        self.rows, self.n_planned, self.wall_time_s = rows, n_planned, wall_time_s

    @property
    def n_missing(self) -> int:
        """Runs not finished."""
        return self.n_planned - len(self.rows)


def run_points(batch: Batch, points: list[RunPoint], backend, progress=None) -> list[dict]:
    """The rows of ``points`` (in their order), computed in chunks on ``backend``;
    :class:`PartialStudy` (with the rows finished) when the backend loses its workers."""
    try:
        # a first chunk of one run: the local backend runs it before forking (see LocalBackend.map)
        parts = [points[:1], *chunks(points[1:], backend.n_workers)] if points else []
        done = (lambda i, rows: progress(len(rows))) if progress else None
        results = backend.map(run_chunk, [(batch, part) for part in parts], done)
    except WorkersLost as lost:
        rows = [r for part in lost.results if part is not None for r in part]
        raise PartialStudy(str(lost), rows, len(points)) from None
    return [r for part in results for r in part]


def timed_points(batch: Batch, points: list[RunPoint], backend, quiet: bool, label: str,
                 t0: float) -> tuple[list[dict], float]:
    """(rows, wall time since ``t0``) of :func:`run_points` with a progress bar labelled
    ``label``; a :class:`PartialStudy` carries the wall time up to the loss."""
    bar = Progress(len(points), quiet, label)
    try:
        rows = run_points(batch, points, backend, bar)
    except PartialStudy as partial:
        partial.wall_time_s = time.perf_counter() - t0
        raise
    finally:
        bar.close()
    return rows, time.perf_counter() - t0


def run_study(scenario: Scenario, spec: MonteCarloSpec, backend, quiet: bool = True):
    """(rows, wall_time_s) of the whole study (planning included)."""
    t0 = time.perf_counter()
    batch, points = plan(scenario, spec)
    return timed_points(batch, points, backend, quiet, "wipcas mc", t0)


@dataclass(frozen=True)
class Study:
    """A finished Monte Carlo study (:func:`study`): ``runs``, one row per sampled run (a table:
    tuple of dicts with the varied quantities and RESULT_COLUMNS, as runs.csv), ``summary``
    (as summary.json: success rate with its 95 % interval, settle-time percentiles, ...)."""
    scenario: Scenario
    spec: MonteCarloSpec
    runs: tuple
    summary: dict

    @property
    def columns(self) -> dict:
        """The runs as columns {name: list}, in runs.csv order."""
        names = list(self.runs[0]) if self.runs else []
        return {k: [r[k] for r in self.runs] for k in names}

    def to_pandas(self):
        """``runs`` as a pandas DataFrame (pandas optional), ``summary`` in ``df.attrs``."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Study.to_pandas() needs pandas, which is optional: "
                              "pip install 'wipcas[pandas]' (or pip install pandas)") from None
        df = pd.DataFrame(list(self.runs))
        df.attrs["summary"] = self.summary
        return df


def study(scenario: Scenario, n: int | None = None, seed: int | None = None,
          workers: int | None = 1) -> Study:
    """Run the scenario's ``[montecarlo]`` study (or a default one, as ``wipcas mc``;
    ``n``, ``seed`` override it) on ``workers`` local processes; returns a :class:`Study`.

        import wipcas, wipcas.montecarlo
        st = wipcas.montecarlo.study(wipcas.load_scenario("robust"), n=20)
        st.summary["success_rate"], st.runs[0]
    """
    from wipcas.studies.backends import make_backend
    from wipcas.studies.stats import summarise
    spec = study_spec(scenario, n, seed)
    backend = make_backend(workers=workers)
    try:
        rows, wall = run_study(scenario, spec, backend, quiet=True)
    finally:
        backend.close()
    summary = summarise(rows, wall, backend.name)
    summary.update(scenario=scenario.name, seed=spec.seed, distribution=spec.distribution.value)
    return Study(scenario, spec, tuple(rows), summary)
