"""SMC gain tuning (issue 5): the objective over the batched step responses, the ESA driver
over the paper's four environments with checkpoint/resume, the DE and random-search
baselines on the same flight budget, and the gains file.

Readings of the paper (docs/tuning.md has the reasons):
- one flight per herbivore: a candidate (c, k) of environment j flies on channel j with the
  base gains on the other three, all four steps at once (the same experiment as the total
  fitness), and channel j's eq (45) feeds environment j. Flying one candidate of every
  environment together was tried first: a diverging channel tumbles the vehicle and ruins
  its partners' fitness (docs/tuning.md). Every iteration adds one "elite" flight of the
  four bests, which measures the total fitness of the current recommendation;
- total fitness = sum of eq (45) over the four channels (at most 40);
- the run ends when every herd is exhausted (below the minimum population), after
  max_iter iterations, or when the sum of the four best fitnesses has not grown by more
  than tol for `patience` iterations; a last flight measures the result.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from firmware_py.airframe import load_airframe
from firmware_py.core.config import C0, K0, CoreConfig, SmcGains
from firmware_py.files import write_atomic
from gcs_scripts.research import esa
from gcs_scripts.research.executors import set_task_threads

CHANNELS = ("z", "phi", "theta", "psi")
PAPER_ENVIRONMENTS = (
    esa.Environment("z", (1.0, 30.0), (20.0, 200.0), (0.5, 5.0), 0.3),
    esa.Environment("phi", (0.2, 0.2), (10.0, 10.0), (0.2, 0.2), 0.08),
    esa.Environment("theta", (0.2, 0.2), (10.0, 10.0), (0.2, 0.2), 0.08),
    esa.Environment("psi", (0.2, 0.2), (10.0, 10.0), (0.2, 0.2), 0.08),
)
CHECKPOINT_VERSION = 1


# --- objective -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepSettings:
    """The step-response experiment each flight runs."""
    duration_s: float = 5.0
    t_step: float = 1.0
    control_hz: float = 500.0
    substeps: int = 1              # RK4 at the control rate: fitness within 5e-4 of 2 substeps, 2/3 the cost


def flights_fitness(cps: np.ndarray, airframe, settings: StepSettings,
                    numba_threads: int | None = None) -> np.ndarray:
    """Eq (45) per channel (B, 4) of the step responses of core vectors cps (B, NCP): one
    batch, in this process or as a task on an executor's worker."""
    set_task_threads(numba_threads)
    s = settings
    from sim_bridge.runners.step_response import fitness, step_responses   # the kernels: only when flown
    t, ref, out = step_responses(cps, airframe, s.duration_s, s.t_step, s.control_hz, s.substeps)
    return fitness(t, ref, out)


class StepObjective:
    """Eq (45) of batches of (c, k) gain sets; the other gains come from `base`. Counts flights.

    With an executor (local processes, a Dask cluster's) a batch is split into tasks of at
    most `per_task` flights; each flight is its own, so the fitness is the same bit for bit."""

    def __init__(self, base: SmcGains, settings: StepSettings = StepSettings(), executor=None,
                 per_task: int = 64) -> None:
        self.base, self.settings = base, settings
        self.airframe = load_airframe("pelican")
        self._vec = CoreConfig(gains=base).vector()
        self.flights = 0
        self.executor, self.per_task = executor, per_task

    def channel_fitness(self, c: np.ndarray, k: np.ndarray) -> np.ndarray:
        """c, k (B, 4) [z, phi, theta, psi] -> fitness (B, 4), all B flights in one batch."""
        c, k = np.atleast_2d(c), np.atleast_2d(k)
        cps = np.tile(self._vec, (len(c), 1))
        cps[:, C0:C0 + 4] = c
        cps[:, K0:K0 + 4] = k
        self.flights += len(c)
        if self.executor is None or len(cps) <= 1:
            return flights_fitness(cps, self.airframe, self.settings)
        parts = np.array_split(cps, -(-len(cps) // self.per_task))
        futures = [self.executor.submit(flights_fitness, p, self.airframe, self.settings, 1) for p in parts]
        return np.concatenate([f.result() for f in futures])

    def total(self, x: np.ndarray) -> np.ndarray:
        """x (B, 8) = [c_z, c_phi, c_theta, c_psi, k_z, ..., k_psi] -> total fitness (B,)."""
        x = np.atleast_2d(x)
        return self.channel_fitness(x[:, :4], x[:, 4:]).sum(axis=1)


def gains_fitness(gains: SmcGains, settings: StepSettings = StepSettings()) -> np.ndarray:
    """Eq (45) per channel of one whole gain set (its own ki, phi, integ_max)."""
    return StepObjective(gains, settings).channel_fitness(np.array([gains.c]), np.array([gains.k]))[0]


def box(envs=PAPER_ENVIRONMENTS) -> np.ndarray:
    """(8, 2) bounds of x = [c (4), k (4)] from the four environments."""
    return np.array([[e.lo[0], e.hi[0]] for e in envs] + [[e.lo[1], e.hi[1]] for e in envs])


# --- the ESA over the four environments ----------------------------------------------------------

@dataclass(frozen=True)
class TuneConfig:
    """Everything that determines a run (kept in the checkpoint)."""
    base: SmcGains
    params: esa.EsaParams = esa.EsaParams()
    envs: tuple = PAPER_ENVIRONMENTS
    step: StepSettings = StepSettings()
    seed: int = 0
    max_iter: int = 100
    patience: int = 10             # one life: a whole generation without progress
    tol: float = 0.01              # on the sum of the four best fitnesses (at most 40)

    def __post_init__(self) -> None:
        if len(self.envs) != 4 or tuple(e.name for e in self.envs) != CHANNELS:
            raise ValueError(f"four environments {CHANNELS} are needed")
        if self.max_iter < 1 or self.patience < 1 or not self.tol >= 0:
            raise ValueError("max_iter and patience must be >= 1, tol >= 0")

    def to_dict(self) -> dict:
        return {"base": self.base.to_dict(), "params": asdict(self.params),
                "envs": [asdict(e) for e in self.envs], "step": asdict(self.step), "seed": self.seed,
                "max_iter": self.max_iter, "patience": self.patience, "tol": self.tol}

    @staticmethod
    def from_dict(d: dict) -> "TuneConfig":
        b = d["base"]
        base = SmcGains(**{k: tuple(v) if isinstance(v, list) else v for k, v in b.items()})
        envs = tuple(esa.Environment(e["name"], tuple(e["lo"]), tuple(e["hi"]), tuple(e["step"]), e["attack"])
                     for e in d["envs"])
        return TuneConfig(base, esa.EsaParams(**d["params"]), envs, StepSettings(**d["step"]),
                          int(d["seed"]), int(d["max_iter"]), int(d["patience"]), float(d["tol"]))


@dataclass
class TuneState:
    envs: list                      # esa.EnvState per environment
    rng: np.random.Generator
    iteration: int = 0
    flights: int = 0
    stall: int = 0
    best_sum: float = -np.inf       # sum of the four environments' best fitness
    history: list = field(default_factory=list)   # [flights so far, total fitness of the elite flight]
    finished: bool = False
    best: list | None = None        # [c (4), k (4), fitness (4)] of the best elite flight so far

    def best_gains(self) -> tuple[np.ndarray, np.ndarray]:
        pts = np.array([s.best_pos for s in self.envs])
        return pts[:, 0], pts[:, 1]


@dataclass(frozen=True)
class TuneResult:
    c: np.ndarray
    k: np.ndarray
    fitness: np.ndarray             # (4,) per channel, measured by the last flight
    flights: int
    iterations: int
    history: list                   # [[flights, total], ...] of the elite flights and the last one

    @property
    def total(self) -> float:
        return float(self.fitness.sum())


def start(cfg: TuneConfig) -> TuneState:
    rng = np.random.default_rng(cfg.seed)
    return TuneState([esa.init(e, cfg.params, rng) for e in cfg.envs], rng)


def iterate(cfg: TuneConfig, st: TuneState, obj: StepObjective) -> None:
    """One ESA iteration of all four environments: one batch of flights, then tell each herd.

    A candidate of environment j flies with the base gains on the other channels, so each
    environment's fitness depends on its own (c, k) only; the last flight (the elite) flies
    the four bests together and measures the current recommendation."""
    asks = [esa.ask(s) for s in st.envs]
    base_c, base_k = np.array(cfg.base.c), np.array(cfg.base.k)
    elite = st.iteration > 0                     # the bests exist after the first evaluation
    n = sum(len(a) for a in asks) + elite
    c, k = np.tile(base_c, (n, 1)), np.tile(base_k, (n, 1))
    rows, at = [], 0
    for j, a in enumerate(asks):
        rows.append(slice(at, at + len(a)))
        c[at:at + len(a), j], k[at:at + len(a), j] = a[:, 0], a[:, 1]
        at += len(a)
    if elite:
        c[-1], k[-1] = st.best_gains()
    fit = obj.channel_fitness(c, k)
    st.flights += n
    if elite:
        _measured(st, c[-1], k[-1], fit[-1])
    st.envs = [s if s.done else esa.tell(s, fit[rows[j], j], cfg.envs[j], cfg.params, st.rng)
               for j, s in enumerate(st.envs)]
    st.iteration += 1
    total = sum(s.best_fit for s in st.envs)
    if total > st.best_sum + cfg.tol:
        st.best_sum, st.stall = total, 0
    else:
        st.stall += 1
    st.finished = (all(s.done for s in st.envs) or st.iteration >= cfg.max_iter
                   or st.stall >= cfg.patience)


def _measured(st: TuneState, c, k, fit) -> None:
    """Record a flight of the four bests; keep the best measured one."""
    st.history.append([st.flights, float(fit.sum())])
    if st.best is None or fit.sum() > sum(st.best[2]):
        st.best = [[float(v) for v in a] for a in (c, k, fit)]


def finish(cfg: TuneConfig, st: TuneState, obj: StepObjective) -> TuneResult:
    """A last flight of the four bests; the result is the best measured combination.

    Each environment's best is found with the base gains on the other channels; flown
    together they couple, so the latest combination is not always the best measured one."""
    c, k = st.best_gains()
    fit = obj.channel_fitness(c[None], k[None])[0]
    st.flights += 1
    _measured(st, c, k, fit)
    bc, bk, bf = (np.array(a) for a in st.best)
    return TuneResult(bc, bk, bf, st.flights, st.iteration, st.history)


def run(cfg: TuneConfig, st: TuneState | None = None, checkpoint: Path | None = None,
        on_iteration=None, executor=None) -> TuneResult:
    """Iterate to the end, saving the checkpoint after every iteration (an interrupted run
    resumes from the last one and ends exactly as an uninterrupted run would). executor: fly
    the batches there (any concurrent.futures executor) instead of in this process."""
    st = st if st is not None else start(cfg)
    obj = StepObjective(cfg.base, cfg.step, executor)
    while not st.finished:
        iterate(cfg, st, obj)
        if checkpoint is not None:
            save_checkpoint(checkpoint, cfg, st)
        if on_iteration is not None:
            on_iteration(st)
    return finish(cfg, st, obj)


# --- checkpoint ----------------------------------------------------------------------------------

def save_checkpoint(path: Path, cfg: TuneConfig, st: TuneState) -> None:
    d = {"version": CHECKPOINT_VERSION, "config": cfg.to_dict(),
         "state": {"envs": [esa.state_to_dict(s) for s in st.envs], "iteration": st.iteration,
                   "flights": st.flights, "stall": st.stall, "best_sum": st.best_sum,
                   "history": st.history, "finished": st.finished, "best": st.best,
                   "rng": st.rng.bit_generator.state}}
    # Python's JSON writes NaN/Infinity (unevaluated fitness, no best yet) and reads them back.
    write_atomic(path, json.dumps(d) + "\n")


def load_checkpoint(path: Path) -> tuple[TuneConfig, TuneState]:
    """Raises ValueError (or OSError) on a missing, unreadable or inconsistent checkpoint."""
    try:
        d = json.loads(Path(path).read_text())
        if d.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"unknown checkpoint version {d.get('version')!r}")
        cfg = TuneConfig.from_dict(d["config"])
        s = d["state"]
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = s["rng"]
        st = TuneState([esa.state_from_dict(e) for e in s["envs"]], rng, int(s["iteration"]),
                       int(s["flights"]), int(s["stall"]), float(s["best_sum"]),
                       [[int(a), float(b)] for a, b in s["history"]], bool(s["finished"]),
                       None if s["best"] is None else [[float(v) for v in a] for a in s["best"]])
        if st.best is not None and [len(a) for a in st.best] != [4, 4, 4]:
            raise ValueError("best is not [c, k, fitness] of 4 channels")
    except (KeyError, TypeError, AttributeError, IndexError, json.JSONDecodeError) as e:
        raise ValueError(f"corrupt checkpoint {path}: {type(e).__name__}: {e}") from None
    if len(st.envs) != 4:
        raise ValueError(f"corrupt checkpoint {path}: {len(st.envs)} environments")
    return cfg, st


# --- gains file ----------------------------------------------------------------------------------

def tuned_gains(result: TuneResult, base: SmcGains, name: str, note: str = "") -> SmcGains:
    """c, k from the tuner; ki, phi, integ_max from the base set."""
    return SmcGains(name=name, c=tuple(float(v) for v in result.c), k=tuple(float(v) for v in result.k),
                    ki=base.ki, phi=base.phi, integ_max=base.integ_max, note=note)


def write_gains(path: Path, gains: SmcGains) -> None:
    """The JSON of firmware_py/data/gains/*.json (load_gains(path) reads it back)."""
    write_atomic(path, json.dumps(gains.to_dict(), indent=2) + "\n")


# --- baselines on the same budget ----------------------------------------------------------------

@dataclass(frozen=True)
class Trace:
    """Best-so-far total fitness after each batch, the best point, and the wall time."""
    method: str
    flights: np.ndarray
    best: np.ndarray
    x: np.ndarray
    wall_s: float

    def flights_to(self, target: float) -> int | None:
        hit = np.flatnonzero(self.best >= target)
        return int(self.flights[hit[0]]) if hit.size else None


class _Spent(Exception):
    pass


class _Budgeted:
    """Counts flights, keeps the best, and stops the optimiser when the budget is spent."""

    def __init__(self, obj: StepObjective, budget: int) -> None:
        self.obj, self.budget = obj, budget
        self.used, self.best, self.x = 0, -np.inf, None
        self.flights: list[int] = []
        self.curve: list[float] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """x (B, 8) -> total fitness (B,); a batch past the budget is cut to what is left."""
        left = self.budget - self.used
        if left <= 0:
            raise _Spent
        x = x[:left]
        f = self.obj.total(x)
        self.used += len(x)
        i = int(np.argmax(f))
        if f[i] > self.best:
            self.best, self.x = float(f[i]), x[i].copy()
        self.flights.append(self.used)
        self.curve.append(self.best)
        if self.used >= self.budget:
            raise _Spent
        return f

    def trace(self, method: str, wall_s: float) -> Trace:
        return Trace(method, np.array(self.flights), np.array(self.curve), self.x, wall_s)


def run_de(obj: StepObjective, bounds: np.ndarray, budget: int, seed: int, popsize: int = 10) -> Trace:
    """scipy's differential evolution, one generation = one batch (vectorized, deferred)."""
    from scipy.optimize import differential_evolution
    f = _Budgeted(obj, budget)
    t0 = time.perf_counter()
    try:
        differential_evolution(lambda x: -f(x.T), bounds, popsize=popsize, maxiter=100_000, tol=0.0,
                               polish=False, vectorized=True, updating="deferred", rng=seed)
    except _Spent:
        pass
    return f.trace("DE", time.perf_counter() - t0)


def run_random(obj: StepObjective, bounds: np.ndarray, budget: int, seed: int, batch: int = 80) -> Trace:
    """Uniform samples in the box, `batch` flights at a time."""
    rng = np.random.default_rng(seed)
    f = _Budgeted(obj, budget)
    t0 = time.perf_counter()
    try:
        while True:
            f(rng.uniform(bounds[:, 0], bounds[:, 1], size=(batch, len(bounds))))
    except _Spent:
        pass
    return f.trace("random", time.perf_counter() - t0)


def esa_trace(result: TuneResult, wall_s: float) -> Trace:
    h = np.array(result.history)
    return Trace("ESA", h[:, 0].astype(int), np.maximum.accumulate(h[:, 1]),
                 np.concatenate([result.c, result.k]), wall_s)


# --- comparison (aftc tune --compare) ------------------------------------------------------------

def plot_convergence(traces: list[Trace], path: Path, title: str) -> Path:
    from gcs_scripts.logs import figures

    @figures.styled
    def draw():
        fig, axes = figures.new_figure()
        panel = axes[0, 0]
        for t in traces:
            panel.step(t.flights, t.best, where="post", label=f"{t.method} (best {t.best[-1]:.3f})")
        panel.set_xlabel("simulated flights (step responses)")
        panel.set_ylabel("best total fitness, eq (45) summed over z, φ, θ, ψ")
        panel.grid(alpha=0.3)
        panel.legend(loc="lower right")
        fig.suptitle(title, fontsize=9)
        return figures.save_figure(fig, path)
    return draw()


def _scenario_rows(gain_sets: list[tuple[str, str]]) -> list[list]:
    """The paper's helix and square, 55 % loss of motor 1 at 40 s, addition, for each gain set."""
    from gcs_scripts.logs.metrics import clean_json, record_summary
    from gcs_scripts.research.reproduce import scenario, survived
    from sim_bridge.runners.offline import simulate
    rows = []
    for label, gains in gain_sets:
        for tr in ("helix", "square"):
            s = clean_json(record_summary(simulate(scenario(tr, "addition", gains=gains))))
            t = s["tracking"]
            rows.append([label, tr, s["completed"] and "yes" or f"no ({s['end_reason']})", survived(s),
                         t["rms_pos_err_before_fault_m"], t["rms_pos_err_after_fault_m"],
                         t["rms_dev_from_fault_free_m"], t["max_att_err_after_fault_rad"],
                         t["max_yaw_err_after_fault_rad"]])
    return rows


def compare(cfg: TuneConfig, result: TuneResult, esa_wall_s: float, gains_path: Path, figure: Path) -> str:
    """DE and random search on the ESA's budget; the tuned gains on the paper's scenarios.
    Returns the markdown tables (docs/tuning.md)."""
    import platform
    from firmware_py.core.config import load_gains
    from gcs_scripts.research.reproduce import _table
    obj = StepObjective(cfg.base, cfg.step)
    bounds = box(cfg.envs)
    traces = [esa_trace(result, esa_wall_s), run_de(obj, bounds, result.flights, cfg.seed),
              run_random(obj, bounds, result.flights, cfg.seed)]
    best_all = max(float(t.best[-1]) for t in traces)
    rows = [[t.method, float(t.best[-1]), t.flights_to(0.95 * best_all), int(t.flights[-1]), t.wall_s,
             *(", ".join(f"{v:.3g}" for v in half) for half in np.split(t.x, [4]))] for t in traces]
    plot_convergence(traces, figure, f"ESA vs DE vs random search, {result.flights} flights each, seed {cfg.seed}")
    sets = [("tuned", str(gains_path)), ("table2", "table2"), ("default", "default")]
    fit = [[name, *(f := gains_fitness(load_gains(g), cfg.step)).tolist(), float(f.sum())] for name, g in sets]
    md = [f"Machine: {platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()};"
          f" base gains {cfg.base.name}, seed {cfg.seed}, step response {cfg.step.duration_s:g} s at"
          f" {cfg.step.control_hz:g} Hz, {cfg.step.substeps} RK4 step(s) per period.", "",
          _table(["method", "best total fitness", f"flights to 95 % of {best_all:.3f}", "flights",
                  "wall time [s]", "c [z, φ, θ, ψ]", "k [z, φ, θ, ψ]"], rows), "",
          "Step fitness, eq (45) per channel, each gain set flown whole:", "",
          _table(["gains", "z", "φ", "θ", "ψ", "total"], fit), "",
          "The paper's scenarios (55 % loss of motor 1 at 40 s, addition reconfiguration, 100 s):", "",
          _table(["gains", "path", "completed", "survived", "RMS err before [m]", "RMS err after [m]",
                  "RMS dev. from fault-free [m]", "max att err (≥5 s after) [rad]", "max yaw err [rad]"],
                 _scenario_rows(sets)), ""]
    return "\n".join(md)
