"""Modified Jaya (MJaya) search over the DFLC learning rates, eqs (15a) and (16) of the paper.

Pure numpy, no ROS and no simulator: the optimizer proposes candidates (:meth:`MJaya.ask`) and is
told their costs (:meth:`MJaya.tell`), so any evaluation backend can drive it (process pool, a ROS
node, an analytic test function). :func:`run_optimizer` is the one loop that the ``tune`` CLI, the
benchmark and the tuner node share.

Update (16), per candidate i and dimension j, with r1, r2 ~ U[0, 1] drawn per candidate and
dimension::

    eta_ij <- eta_ij + r1_ij * (eta_j^best - |eta_ij|) - r2_ij * (eta_j^worst(d) - |eta_ij|)

where ``worst(d)`` is the worst candidate, or the second-worst one with probability
``p_second_worst`` (drawn once per candidate and iteration). Classic Jaya (Rao 2016) is the same
rule with the worst candidate always (``classic=True``). After each update the candidate is
projected onto the admissible set (15a): the box bounds of Table 1 and the step-size condition
``lambda_max(Gamma) < 2 / L_J`` with ``Gamma = diag(eta_w, eta_c, eta_sigma)``, i.e.
``max_j eta_j < 2 / L_J`` (see :func:`project`).

Iteration count: iteration 0 evaluates the initial population, iterations 1..K-1 evaluate the
updated candidates, so a run costs exactly ``P * K`` candidate evaluations.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

ETA_NAMES: tuple[str, str, str] = ('eta_w', 'eta_c', 'eta_sigma')
# Table 1 learning-rate bounds.
ETA_LOWER: tuple[float, float, float] = (1e-4, 1e-4, 1e-5)
ETA_UPPER: tuple[float, float, float] = (1e-2, 5e-3, 1e-3)
# Default Lipschitz bound of the instantaneous cost gradient, see :class:`MJayaConfig`.
DEFAULT_LIPSCHITZ = 1.0


class MJayaError(ValueError):
    """An optimizer setting, bound or told cost is invalid; the message names it."""


@dataclass(frozen=True)
class Bounds:
    """Box bounds (15a) of the search variables, in the variables' own units (here: eta, 1)."""

    lower: tuple[float, ...] = ETA_LOWER
    upper: tuple[float, ...] = ETA_UPPER
    names: tuple[str, ...] = ETA_NAMES

    def __post_init__(self) -> None:
        """Validate the shape and ordering of the bounds."""
        if not (len(self.lower) == len(self.upper) == len(self.names)) or not self.names:
            msg = (f'bounds: lower ({len(self.lower)}), upper ({len(self.upper)}) and names '
                   f'({len(self.names)}) must have the same non-zero length')
            raise MJayaError(msg)
        for name, lo, hi in zip(self.names, self.lower, self.upper, strict=True):
            if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
                msg = f'bounds.{name}: need finite 0 <= lower < upper, got [{lo}, {hi}]'
                raise MJayaError(msg)

    @property
    def dim(self) -> int:
        """Number of search variables."""
        return len(self.names)

    def arrays(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper bounds as float arrays."""
        return np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)


@dataclass(frozen=True)
class MJayaConfig:
    """MJaya settings.

    population : P candidates per iteration.
    iterations : K iterations, including the evaluation of the initial population (P*K evals).
    p_second_worst : probability that the repulsion term of (16) uses the second-worst candidate
        instead of the worst (the paper's "prescribed probability"; its value is not given).
    greedy : Rao's rule, an updated candidate replaces its parent only if its cost is lower.
        With ``greedy=False`` the population is replaced by the updated candidates each iteration
        (the best ever evaluated candidate is still tracked and returned).
    classic : classic Jaya, the repulsion always uses the worst candidate (p_second_worst ignored).
    lipschitz : L_J, Lipschitz constant of the gradient of the instantaneous cost E_k = e_k^2 / 2
        with respect to the fuzzy parameters (eq 22). The cap of (23) is max(eta) < 2 / L_J.
        Default 1.0: for the consequent block, law (11) uses grad_W E = e * fbar / 2 with the
        normalized firing strengths fbar (||fbar||_2 <= ||fbar||_1 = 1), so the Hessian
        fbar fbar^T / 2 has norm <= 1/2 <= 1. The centre/spread blocks scale with g_max^2, which
        depends on sigma_min; no closed-form bound is derived, hence L_J is a parameter. With the
        default the cap (2.0) is far above Table 1's upper bounds, as the paper calls those bounds
        stability-admissible.
    cap_margin : the strict inequality is enforced as max(eta) <= cap_margin * 2 / L_J.
    log_space : search in log10(eta) (bounds span two decades). The update then acts on
        z = log10(eta) without the |.| of (16) (z < 0); initial population log-uniform. The
        paper searches in eta directly (default False).
    """

    population: int = 20
    iterations: int = 50
    p_second_worst: float = 0.3
    greedy: bool = True
    classic: bool = False
    lipschitz: float = DEFAULT_LIPSCHITZ
    cap_margin: float = 0.999
    log_space: bool = False

    def __post_init__(self) -> None:
        """Validate the settings."""
        if int(self.population) != self.population or self.population < 3:
            msg = (f'population must be an integer >= 3 (best, worst, second-worst), '
                   f'got {self.population}')
            raise MJayaError(msg)
        if int(self.iterations) != self.iterations or self.iterations < 1:
            msg = f'iterations must be an integer >= 1, got {self.iterations}'
            raise MJayaError(msg)
        if not 0.0 <= self.p_second_worst <= 1.0:
            msg = f'p_second_worst must be in [0, 1], got {self.p_second_worst}'
            raise MJayaError(msg)
        if not (np.isfinite(self.lipschitz) and self.lipschitz > 0.0):
            msg = f'lipschitz (L_J) must be finite and > 0, got {self.lipschitz}'
            raise MJayaError(msg)
        if not 0.0 < self.cap_margin < 1.0:
            msg = f'cap_margin must be in (0, 1), got {self.cap_margin}'
            raise MJayaError(msg)

    @property
    def step_cap(self) -> float:
        """Largest admissible learning rate, cap_margin * 2 / L_J (eq 23)."""
        return self.cap_margin * 2.0 / self.lipschitz


def project(eta: ArrayLike, bounds: Bounds, step_cap: float) -> NDArray[np.float64]:
    """Project candidates (..., dim) onto the admissible set (15a): box, then max(eta) <= cap.

    Gamma = diag(eta) has lambda_max = max_j eta_j, so (23) caps every component at ``step_cap``.
    Raises :class:`MJayaError` when the cap lies below a lower bound (empty admissible set).
    """
    lower, upper = bounds.arrays()
    if step_cap <= 0.0 or np.any(lower > step_cap):
        msg = (f'admissible set (15a) is empty: step-size cap 2/L_J = {step_cap:g} is below a '
               f'lower bound {dict(zip(bounds.names, bounds.lower, strict=True))}')
        raise MJayaError(msg)
    arr = np.asarray(eta, dtype=float)
    arr = np.where(np.isfinite(arr), arr, lower)
    return np.minimum(np.clip(arr, lower, upper), step_cap)


def jaya_update(population: NDArray[np.float64], best: NDArray[np.float64],
                repulsor: NDArray[np.float64], r1: NDArray[np.float64],
                r2: NDArray[np.float64], *, use_abs: bool = True) -> NDArray[np.float64]:
    """Eq (16): ``x + r1 (best - |x|) - r2 (repulsor - |x|)`` (repulsor per candidate, (P, dim)).

    ``use_abs=False`` drops the |.| (log-space search, where coordinates are negative).
    """
    ref = np.abs(population) if use_abs else population
    return population + r1 * (best - ref) - r2 * (repulsor - ref)


@dataclass
class IterationRecord:
    """One iteration: the evaluated candidates and the population after acceptance."""

    iteration: int
    candidates: list[list[float]]
    costs: list[float]
    best_j: float
    mean_j: float
    best_eta: list[float]
    best_ever_j: float
    best_ever_eta: list[float]
    evaluations: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return dict(self.__dict__)


@dataclass
class MJayaResult:
    """Outcome of a run: best candidate ever evaluated, its cost, the history."""

    best_eta: NDArray[np.float64]
    best_j: float
    evaluations: int
    history: list[IterationRecord] = field(default_factory=list)


class MJaya:
    """Ask/tell MJaya optimizer (see module docstring); randomness from the injected generator."""

    def __init__(self, bounds: Bounds | None = None, config: MJayaConfig | None = None,
                 rng: np.random.Generator | None = None,
                 initial: ArrayLike | None = None) -> None:
        """Set up the optimizer; ``initial`` (P, dim) overrides the random initial population."""
        self.bounds = bounds if bounds is not None else Bounds()
        self.config = config if config is not None else MJayaConfig()
        if rng is None:
            msg = 'rng: pass a numpy.random.Generator (randomness is injected, never global)'
            raise MJayaError(msg)
        self.rng = rng
        self.iteration = 0
        self.evaluations = 0
        self.population: NDArray[np.float64] | None = None   # eta, (P, dim)
        self.costs: NDArray[np.float64] | None = None
        self.best_ever_eta: NDArray[np.float64] | None = None
        self.best_ever_j = float('inf')
        self.history: list[IterationRecord] = []
        self._pending: NDArray[np.float64] | None = None
        project(np.asarray(self.bounds.lower), self.bounds, self.config.step_cap)  # non-empty
        self._initial = None if initial is None else self._check_initial(initial)

    # ----------------------------------------------------------------------------- helpers
    def _check_initial(self, initial: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(initial, dtype=float)
        shape = (self.config.population, self.bounds.dim)
        if arr.shape != shape:
            msg = f'initial population: expected shape {shape}, got {arr.shape}'
            raise MJayaError(msg)
        return project(arr, self.bounds, self.config.step_cap)

    def _to_search(self, eta: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.log10(eta) if self.config.log_space else eta

    def _from_search(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.power(10.0, z) if self.config.log_space else z

    def _initial_population(self) -> NDArray[np.float64]:
        lower, upper = self.bounds.arrays()
        u = self.rng.random((self.config.population, self.bounds.dim))
        if self.config.log_space:
            lo = np.log10(np.maximum(lower, np.finfo(float).tiny))
            eta = np.power(10.0, lo + u * (np.log10(upper) - lo))
        else:
            eta = lower + u * (upper - lower)
        return project(eta, self.bounds, self.config.step_cap)

    @property
    def done(self) -> bool:
        """True once K iterations have been told."""
        return self.iteration >= self.config.iterations

    # ------------------------------------------------------------------------- ask / tell
    def ask(self) -> NDArray[np.float64]:
        """Candidates (P, dim) to evaluate next; the same until :meth:`tell` is called."""
        if self.done:
            msg = f'iterations: all {self.config.iterations} iterations are done'
            raise MJayaError(msg)
        if self._pending is not None:
            return self._pending.copy()
        if self.population is None:
            cand = self._initial if self._initial is not None else self._initial_population()
        else:
            cand = self._propose()
        self._pending = cand
        return cand.copy()

    def _propose(self) -> NDArray[np.float64]:
        pop, cost = self.population, self.costs
        if pop is None or cost is None:
            msg = 'ask: no evaluated population to update'
            raise MJayaError(msg)
        n, dim = pop.shape
        order = np.argsort(cost, kind='stable')            # ascending; ties keep index order
        best, worst, second = order[0], order[-1], order[-2]
        r1 = self.rng.random((n, dim))
        r2 = self.rng.random((n, dim))
        coin = self.rng.random(n)
        if self.config.classic:
            rep_index = np.full(n, worst)
        else:
            rep_index = np.where(coin < self.config.p_second_worst, second, worst)
        z = self._to_search(pop)
        new_z = jaya_update(z, z[best], z[rep_index], r1, r2, use_abs=not self.config.log_space)
        return project(self._from_search(new_z), self.bounds, self.config.step_cap)

    def tell(self, costs: ArrayLike) -> IterationRecord:
        """Report the costs (P,) of the last asked candidates; returns the iteration's record."""
        if self._pending is None:
            msg = 'tell: call ask() first'
            raise MJayaError(msg)
        j = np.asarray(costs, dtype=float).reshape(-1)
        if j.shape != (self.config.population,):
            msg = f'tell: expected {self.config.population} costs, got shape {j.shape}'
            raise MJayaError(msg)
        if not np.all(np.isfinite(j)):
            msg = f'tell: costs must be finite (the objective penalizes falls), got {j.tolist()}'
            raise MJayaError(msg)
        cand = self._pending
        if self.population is None or self.costs is None:
            self.population, self.costs = cand.copy(), j.copy()
        elif self.config.greedy:
            better = j < self.costs
            self.population = np.where(better[:, None], cand, self.population)
            self.costs = np.where(better, j, self.costs)
        else:
            self.population, self.costs = cand.copy(), j.copy()
        k = int(np.argmin(j))
        if j[k] < self.best_ever_j:
            self.best_ever_j, self.best_ever_eta = float(j[k]), cand[k].copy()
        self.evaluations += j.size
        b = int(np.argmin(self.costs))
        record = IterationRecord(
            iteration=self.iteration, candidates=cand.tolist(), costs=j.tolist(),
            best_j=float(self.costs[b]), mean_j=float(np.mean(self.costs)),
            best_eta=self.population[b].tolist(), best_ever_j=self.best_ever_j,
            best_ever_eta=np.asarray(self.best_ever_eta).tolist(), evaluations=self.evaluations)
        self.history.append(record)
        self.iteration += 1
        self._pending = None
        return record

    def result(self) -> MJayaResult:
        """Best candidate ever evaluated and the history so far."""
        if self.best_ever_eta is None:
            msg = 'result: nothing has been evaluated yet'
            raise MJayaError(msg)
        return MJayaResult(best_eta=self.best_ever_eta.copy(), best_j=self.best_ever_j,
                           evaluations=self.evaluations, history=list(self.history))

    # --------------------------------------------------------------------- checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume bit-identically (JSON-serializable)."""
        return {
            'iteration': self.iteration,
            'evaluations': self.evaluations,
            'population': None if self.population is None else self.population.tolist(),
            'costs': None if self.costs is None else self.costs.tolist(),
            'best_ever_j': self.best_ever_j if self.best_ever_eta is not None else None,
            'best_ever_eta': None if self.best_ever_eta is None else self.best_ever_eta.tolist(),
            'pending': None if self._pending is None else self._pending.tolist(),
            'initial': None if self._initial is None else self._initial.tolist(),
            'rng_state': self.rng.bit_generator.state,
            'history': [r.to_dict() for r in self.history],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (same bounds/config expected; the caller checks that)."""
        try:
            self.iteration = int(state['iteration'])
            self.evaluations = int(state['evaluations'])
            pop, cost = state['population'], state['costs']
            self.population = None if pop is None else np.asarray(pop, dtype=float)
            self.costs = None if cost is None else np.asarray(cost, dtype=float)
            be = state['best_ever_eta']
            self.best_ever_eta = None if be is None else np.asarray(be, dtype=float)
            self.best_ever_j = float('inf') if be is None else float(state['best_ever_j'])
            pend, init = state['pending'], state['initial']
            self._pending = None if pend is None else np.asarray(pend, dtype=float)
            self._initial = None if init is None else np.asarray(init, dtype=float)
            self.rng.bit_generator.state = state['rng_state']
            self.history = [IterationRecord(**r) for r in state['history']]
        except (KeyError, TypeError, ValueError) as exc:
            msg = f'optimizer state: invalid or missing field ({exc})'
            raise MJayaError(msg) from None


EvaluateBatch = Callable[[NDArray[np.float64]], Sequence[float] | NDArray[np.float64]]


def run_optimizer(optimizer: MJaya, evaluate_batch: EvaluateBatch,
                  callback: Callable[[MJaya, IterationRecord], None] | None = None
                  ) -> MJayaResult:
    """Drive ``optimizer`` to completion: ask, ``evaluate_batch(candidates) -> costs``, tell.

    ``callback(optimizer, record)`` runs after each iteration (checkpointing, progress, a ROS
    publisher). Resumes transparently from a restored optimizer state.
    """
    while not optimizer.done:
        cand = optimizer.ask()
        record = optimizer.tell(evaluate_batch(cand))
        if callback is not None:
            callback(optimizer, record)
    return optimizer.result()
