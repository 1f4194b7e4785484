"""Ecological Systems Algorithm (paper's Appendix C): a herd of herbivores forages a 2-D
environment for the highest fitness while a pack of carnivores hunts it.

Pure and deterministic: no I/O, no clock, no quadrotor. State is frozen dataclasses of
numpy arrays; every random draw comes from the `numpy.random.Generator` passed in, in
a fixed order, so a seed (or a saved generator state) fixes the whole run. Interface:

    state = init(env, params, rng)
    while not state.done:
        state = tell(state, fitness_fn(ask(state)), env, params, rng)

The paper's prose, and where it is silent the reading chosen (docs/tuning.md):
- a move: every herbivore steps by U(-step, step) per coordinate, clipped to the
  environment; one move per iteration, and its new location is evaluated (the batch);
- better food than its last location: it eats (health x AugA) and, if its health is at
  least the threshold (20), a baby (initial health, age 0) is born there; worse: health
  x DecA and no baby, unless the fitness there is at least EpsF, when it eats anyway;
- death below 10 health, or after `life` moves, whatever the health;
- carnivores move at random by the same steps, or one step towards the prey they
  follow; within the attack distance of a herbivore (distances with the second
  coordinate scaled by step[0]/step[1], so that z's [c, k] box counts in c units)
  they attack: a healthier prey escapes `escape_steps` steps in a random direction
  with its health x Dec and is followed; otherwise it is eaten, the carnivore's health
  x Aug and a baby carnivore is born; a carnivore that did not eat: health x DecP;
- babies beyond the caps `max_herd` / `max_pack` are not born (the fittest first);
- the environment is exhausted (done) when fewer than `min_population` herbivores live.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class EsaParams:
    herbivores: int = 80
    carnivores: int = 5
    health0: float = 100.0
    life: int = 10                    # moves
    health_threshold: float = 20.0    # health needed to breed
    death_health: float = 10.0
    aug_a: float = 3.0                # herbivore eats
    dec_a: float = 0.98               # herbivore finds worse food
    dec: float = 0.8                  # herbivore survives an attack
    aug: float = 1.2                  # carnivore eats
    dec_p: float = 0.8                # carnivore does not eat
    eps_f: float = 1.0                # fitness that feeds a herbivore even where it got worse
    min_population: int = 4
    max_herd: int = 80                # carrying capacity (paper: none given)
    max_pack: int = 20
    escape_steps: float = 3.0         # length of an escape, in steps (paper: "a random direction")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"ESA parameter {f.name} must be finite and >= 0, not {v}")
        if self.herbivores < 1 or self.life < 1:
            raise ValueError("ESA needs at least 1 herbivore and a life of at least 1 move")
        if self.max_herd < self.herbivores:
            raise ValueError(f"max_herd ({self.max_herd}) must be >= herbivores ({self.herbivores})")
        if self.max_pack < self.carnivores:
            raise ValueError(f"max_pack ({self.max_pack}) must be >= carnivores ({self.carnivores})")


@dataclass(frozen=True)
class Environment:
    """A 2-D search box: coordinates (x, y) in [lo, hi], step sizes and the attack distance."""
    name: str
    lo: tuple[float, float]
    hi: tuple[float, float]
    step: tuple[float, float]
    attack: float

    def __post_init__(self) -> None:
        vals = (*self.lo, *self.hi, *self.step, self.attack)
        if len(self.lo) != 2 or len(self.hi) != 2 or len(self.step) != 2:
            raise ValueError(f"environment {self.name}: lo, hi and step need 2 values")
        if not all(np.isfinite(v) for v in vals):
            raise ValueError(f"environment {self.name}: bounds, steps and attack distance must be finite")
        if any(a > b for a, b in zip(self.lo, self.hi)):
            raise ValueError(f"environment {self.name}: lower bound above upper bound {self.lo} > {self.hi}")
        if any(s <= 0 for s in self.step) or self.attack < 0:
            raise ValueError(f"environment {self.name}: steps must be > 0 and the attack distance >= 0")

    def clip(self, p: np.ndarray) -> np.ndarray:
        return np.clip(p, self.lo, self.hi)

    def metric(self) -> np.ndarray:
        """Per-coordinate scale of distances (in units of the first coordinate's step)."""
        return np.array([1.0, self.step[0] / self.step[1]])


@dataclass(frozen=True, eq=False)
class Animals:
    """Individuals of one species: ids, positions (n, 2), health, age (moves), and
    per species: fitness at the position (herbivores; NaN before the first evaluation)
    or the id of the prey followed (carnivores; -1: none)."""
    id: np.ndarray
    pos: np.ndarray
    health: np.ndarray
    age: np.ndarray
    fit: np.ndarray
    target: np.ndarray

    def __len__(self) -> int:
        return len(self.id)

    def take(self, idx) -> "Animals":
        return Animals(*(getattr(self, f.name)[idx] for f in fields(self)))

    @staticmethod
    def concat(a: "Animals", b: "Animals") -> "Animals":
        return Animals(*(np.concatenate([getattr(a, f.name), getattr(b, f.name)]) for f in fields(Animals)))

    @staticmethod
    def new(ids, pos, health0: float, fit=None) -> "Animals":
        n = len(ids)
        return Animals(np.asarray(ids, np.int64), np.asarray(pos, float).reshape(n, 2),
                       np.full(n, float(health0)), np.zeros(n, np.int64),
                       np.full(n, np.nan) if fit is None else np.asarray(fit, float),
                       np.full(n, -1, np.int64))


@dataclass(frozen=True, eq=False)
class EnvState:
    herd: Animals
    pack: Animals
    proposal: np.ndarray          # (n_herd, 2): where each herbivore moves, awaiting its fitness
    next_id: int
    iteration: int                # evaluations told so far
    best_pos: np.ndarray          # (2,)
    best_fit: float
    done: bool


def _uniform_in(env: Environment, n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(env.lo, env.hi, size=(n, 2))


def _moves(pos: np.ndarray, env: Environment, rng: np.random.Generator) -> np.ndarray:
    return env.clip(pos + rng.uniform(-1.0, 1.0, size=pos.shape) * np.asarray(env.step))


def init(env: Environment, params: EsaParams, rng: np.random.Generator) -> EnvState:
    """Herd and pack spread uniformly over the environment; the first ask is the herd itself."""
    nh, nc = params.herbivores, params.carnivores
    herd = Animals.new(np.arange(nh), _uniform_in(env, nh, rng), params.health0)
    pack = Animals.new(np.arange(nh, nh + nc), _uniform_in(env, nc, rng), params.health0)
    return EnvState(herd, pack, herd.pos.copy(), nh + nc, 0, np.full(2, np.nan), -np.inf, False)


def ask(state: EnvState) -> np.ndarray:
    """Points (n, 2) to evaluate: the herd's next locations (empty once done)."""
    return state.proposal if not state.done else np.zeros((0, 2))


def tell(state: EnvState, fitness, env: Environment, params: EsaParams,
         rng: np.random.Generator) -> EnvState:
    """One iteration: the herd eats, breeds, ages and dies; the pack hunts; the herd's next moves."""
    if state.done:
        raise ValueError("tell() on an exhausted environment")
    f = np.asarray(fitness, dtype=float)
    if f.shape != (len(state.herd),):
        raise ValueError(f"expected {len(state.herd)} fitness values, got shape {f.shape}")
    f = np.where(np.isnan(f), -np.inf, f)
    best_pos, best_fit = state.best_pos, state.best_fit
    if f.size and f.max() > best_fit:
        i = int(np.argmax(f))
        best_pos, best_fit = state.proposal[i].copy(), float(f[i])

    h, p = params, state.herd
    moved = ~np.isnan(p.fit)                   # False only on the first evaluation
    improved = moved & (f > p.fit)
    eats = improved | (moved & (f >= h.eps_f))
    health = np.where(moved, p.health * np.where(eats, h.aug_a, h.dec_a), p.health)
    age = p.age + moved
    herd = Animals(p.id, state.proposal.copy(), health, age, f.copy(), p.target)
    # Babies where the food got better and the parent is healthy enough; the fittest first.
    breeders = np.flatnonzero(improved & (health >= h.health_threshold))
    breeders = breeders[np.argsort(-f[breeders], kind="stable")]
    alive = (age < h.life) & (health >= h.death_health)
    room = max(0, h.max_herd - int(alive.sum()))
    breeders = breeders[:room]
    next_id = state.next_id
    babies = Animals.new(np.arange(next_id, next_id + len(breeders)), herd.pos[breeders], h.health0,
                         fit=f[breeders])
    next_id += len(breeders)
    herd = Animals.concat(herd.take(alive), babies)

    herd, pack, next_id = _hunt(herd, state.pack, next_id, env, params, rng)

    done = len(herd) < h.min_population
    proposal = np.zeros((0, 2)) if done else _moves(herd.pos, env, rng)
    return EnvState(herd, pack, proposal, next_id, state.iteration + 1, best_pos, best_fit, done)


def _hunt(herd: Animals, pack: Animals, next_id: int, env: Environment, params: EsaParams,
          rng: np.random.Generator) -> tuple[Animals, Animals, int]:
    """The carnivores move and attack, one after the other in id order."""
    h = params
    step, metric = np.asarray(env.step), env.metric()
    hpos, hhealth = herd.pos.copy(), herd.health.copy()
    eaten = np.zeros(len(herd), bool)
    cpos, chealth, ctarget = pack.pos.copy(), pack.health.copy(), pack.target.copy()
    cubs = []
    for j in range(len(pack)):
        follow = np.flatnonzero((herd.id == ctarget[j]) & ~eaten)
        if follow.size:
            cpos[j] = env.clip(cpos[j] + np.clip(hpos[follow[0]] - cpos[j], -step, step))
        else:
            ctarget[j] = -1
            cpos[j] = _moves(cpos[j:j + 1], env, rng)[0]
        d = np.sqrt((((hpos - cpos[j]) * metric) ** 2).sum(axis=1)) if len(herd) else np.zeros(0)
        d[eaten] = np.inf
        near = np.flatnonzero(d <= env.attack)
        if not near.size:
            chealth[j] *= h.dec_p
            continue
        prey = follow[0] if follow.size and follow[0] in near else near[np.argmin(d[near])]
        if hhealth[prey] > chealth[j]:          # the prey escapes, injured; the hunter stays hungry
            angle = rng.uniform(0.0, 2.0 * np.pi)
            jump = h.escape_steps * step * np.array([np.cos(angle), np.sin(angle)])
            hpos[prey] = env.clip(hpos[prey] + jump)
            hhealth[prey] *= h.dec
            chealth[j] *= h.dec_p
            ctarget[j] = herd.id[prey]
        else:
            eaten[prey] = True
            chealth[j] *= h.aug
            ctarget[j] = -1
            if chealth[j] >= h.health_threshold and len(pack) + len(cubs) < h.max_pack:
                cubs.append(cpos[j].copy())
    age = pack.age + 1
    pack = Animals(pack.id, cpos, chealth, age, pack.fit, ctarget)
    pack = pack.take((age < h.life) & (chealth >= h.death_health))
    if cubs:
        pack = Animals.concat(pack, Animals.new(np.arange(next_id, next_id + len(cubs)), cubs, h.health0))
        next_id += len(cubs)
    herd = Animals(herd.id, hpos, hhealth, herd.age, herd.fit, herd.target).take(~eaten)
    return herd, pack, next_id


def search(env: Environment, params: EsaParams, fn, rng: np.random.Generator,
           max_iter: int = 100) -> EnvState:
    """Maximise fn (points (n, 2) -> fitness (n,)) in one environment until it is exhausted
    or max_iter evaluations have been told."""
    state = init(env, params, rng)
    while not state.done and state.iteration < max_iter:
        state = tell(state, fn(ask(state)), env, params, rng)
    return state


# --- plain-data form (for checkpoints) -----------------------------------------------------------

def state_to_dict(s: EnvState) -> dict:
    animals = lambda a: {f.name: getattr(a, f.name).tolist() for f in fields(Animals)}  # noqa: E731
    return {"herd": animals(s.herd), "pack": animals(s.pack), "proposal": s.proposal.tolist(),
            "next_id": s.next_id, "iteration": s.iteration, "best_pos": s.best_pos.tolist(),
            "best_fit": s.best_fit, "done": s.done}


def state_from_dict(d: dict) -> EnvState:
    def animals(a):
        kinds = {"id": np.int64, "age": np.int64, "target": np.int64}
        out = {f.name: np.asarray(a[f.name], dtype=kinds.get(f.name, float)) for f in fields(Animals)}
        out["pos"] = out["pos"].reshape(-1, 2)
        n = len(out["id"])
        if any(len(v) != n for v in out.values()):
            raise ValueError("inconsistent animal arrays")
        return Animals(**out)
    herd = animals(d["herd"])
    proposal = np.asarray(d["proposal"], float).reshape(-1, 2)
    done = bool(d["done"])
    if not done and len(proposal) != len(herd):
        raise ValueError("proposal does not match the herd")
    return EnvState(herd, animals(d["pack"]), proposal, int(d["next_id"]), int(d["iteration"]),
                    np.asarray(d["best_pos"], float).reshape(2), float(d["best_fit"]), done)
