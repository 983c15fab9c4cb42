"""C-MORE: contextual model-based relative entropy stochastic search (Tangkaratt et al., 2017).

The episodic task is a one-step MDP: observe a context ``c``, choose MP weights ``w``, receive
the episode return ``R``. C-MORE keeps a Gaussian search distribution with a mean linear in the
context features ``phi(c) = c`` and a context-free covariance,

    pi(w | c) = N(w | K c + k, Q),

and one iteration of :class:`CMORE` is:

1. sample ``N = episodes_per_iteration`` contexts (env resets) and one ``w ~ pi(. | c)`` each;
   run the episodes; append ``(c, w, R)`` to a pool of the last ``pool_size`` samples;
2. fit the quadratic surrogate ``R^(c, w) = w^T A w + w^T B c + w^T a + (terms in c only)``
   by ridge regression (``ridge``) on the pool, returns standardised by the pool's mean and
   standard deviation, weights whitened by the current ``pi`` (``z = Q^{-1/2}(w - K c - k)``,
   which leaves the model class unchanged and makes the ridge penalty scale-free), and made
   concave (``concavity``);
3. the closed-form solution of ``max E_c E_pi[R^]`` subject to ``E_c KL(pi || pi_old) <= eps``
   and ``H(pi) >= beta``: ``pi(w|c) ∝ pi_old(w|c)^(eta/(eta+omega)) exp(R^(c,w)/(eta+omega))``,
   i.e. with ``F = (eta Q^{-1} - 2A)^{-1}``:
   ``Q' = (eta + omega) F``, ``K' = F (eta Q^{-1} K + B)``, ``k' = F (eta Q^{-1} k + a)``,
   where ``(eta > 0, omega >= 0)`` minimise the convex dual (Abdolmaleki et al., 2015, Eq. 4
   with contexts)
   ``g = eta eps - omega beta + 1/N sum_c [ (f_c^T F f_c - eta m_c^T Q^{-1} m_c) / 2 ]
   - eta/2 ln|2 pi Q| + (eta+omega)/2 ln|2 pi (eta+omega) F|``, ``m_c = K c + k``,
   ``f_c = eta Q^{-1} m_c + B c + a``, solved with ``scipy.optimize.minimize`` (L-BFGS-B on
   ``ln eta``, ``ln omega``) over the contexts of the last iteration.

The entropy bound is MORE's schedule ``beta = gamma (H(pi_old) - H0) + H0``.

Hyperparameters (defaults; the same for every task):

===================== ========= ===============================================================
name                  default   source
===================== ========= ===============================================================
kl_bound ``eps``      0.5       chosen here: the KL bound of MORE's experiments (Abdolmaleki
                                et al. 2015); Tangkaratt et al. do not tune it per task
entropy_gamma         0.99      MORE's entropy schedule (Abdolmaleki et al. 2015)
entropy_floor ``H0``  -75       MORE's entropy schedule (Abdolmaleki et al. 2015)
episodes_per_iteration 50       chosen here (C-MORE samples few episodes per iteration and
                                reuses the pool); 10^6 env steps of T = 200 are 100 iterations
pool_size             500       chosen here: >= the 406 features of the full quadratic model
                                for 25 weights and 2 context dims, so the fit is determined
ridge                 1e-3      chosen here (the paper reduces the dimension instead; this
                                implementation fits the full quadratic with a ridge penalty)
concavity             0.01      chosen here: the fitted quadratic term is made concave by
                                clipping its eigenvalues (whitened coordinates) to at most
                                -0.01 x the largest magnitude. Without it the covariance grew
                                along directions of positive or flat curvature (largest
                                eigenvalue 1431 after 10^6 env steps on Reacher5d-sparse) and
                                the return fell back to that of the zero-weight policy
init_std              1.0       the value bb-trpl starts from (same MP weight units)
===================== ========= ===============================================================

Reproducibility: the first reset of iteration ``i`` is seeded from ``(seed, i)``; all sampling
uses the learner's NumPy generator, which :meth:`CMORE.state_dict` saves, so a restored
learner continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import ast
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import scipy.optimize
import torch

from et_agent.loop import Collector, Stats

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class CMOREConfig:
    """C-MORE hyperparameters (module docstring for the sources)."""

    kl_bound: float = 0.5
    entropy_gamma: float = 0.99
    entropy_floor: float = -75.0
    episodes_per_iteration: int = 50
    pool_size: int = 500
    ridge: float = 1e-3
    concavity: float = 0.01
    init_std: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("episodes_per_iteration", "pool_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 2:
                raise ValueError(f"CMOREConfig: {name} must be an integer >= 2, got {value!r}")
        if self.pool_size < self.episodes_per_iteration:
            raise ValueError(
                f"CMOREConfig: pool_size ({self.pool_size}) must be >= episodes_per_iteration "
                f"({self.episodes_per_iteration})"
            )
        for name in ("kl_bound", "ridge", "init_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"CMOREConfig: {name} must be finite and > 0, got {value!r}")
        if not 0.0 < self.concavity <= 1.0:
            raise ValueError(f"CMOREConfig: concavity must be in (0, 1], got {self.concavity!r}")
        if not 0.0 <= self.entropy_gamma <= 1.0:
            raise ValueError(
                f"CMOREConfig: entropy_gamma must be in [0, 1], got {self.entropy_gamma!r}"
            )
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"CMOREConfig: seed must be a non-negative integer, got {self.seed!r}")


@dataclass(frozen=True)
class Surrogate:
    """``R^(c, w) = w^T A w + w^T B c + w^T a + const(c)``; ``A`` ``(d, d)`` symmetric,
    ``B`` ``(d, c)``, ``a`` ``(d,)`` (standardised return units)."""

    A: np.ndarray
    B: np.ndarray
    a: np.ndarray


class CMORE:
    """The C-MORE learner for contexts of size ``context_dim`` and ``weight_dim`` MP weights."""

    def __init__(self, context_dim: int, weight_dim: int, config: CMOREConfig | None = None):
        self.config = config = CMOREConfig() if config is None else config
        self.context_dim, self.weight_dim = context_dim, weight_dim
        self.K = np.zeros((weight_dim, context_dim))
        self.k = np.zeros(weight_dim)
        self.Q = np.eye(weight_dim) * config.init_std**2
        self.pool = np.zeros((0, context_dim + weight_dim + 1))  # rows: c, w, R
        self.rng = np.random.default_rng(config.seed)
        self.iteration = 0

    def act(self, contexts: np.ndarray) -> np.ndarray:
        """The mean weights ``K c + k``, ``(B, d)``, for contexts ``(B, context_dim)``."""
        return np.asarray(contexts, dtype=np.float64) @ self.K.T + self.k

    def entropy(self) -> float:
        """Entropy of ``pi(. | c)`` in nats (the same for every context)."""
        return float(0.5 * (np.linalg.slogdet(self.Q)[1] + self.weight_dim * (1.0 + _LOG_2PI)))

    def collect(self, collector: Collector) -> np.ndarray:
        """Run ``episodes_per_iteration`` episodes; rows ``(c, w, R)``, shape ``(N, c + d + 1)``."""
        seeds = np.random.SeedSequence((self.config.seed, self.iteration))
        chol = np.linalg.cholesky(self.Q)

        def sample(context: np.ndarray) -> np.ndarray:
            c = np.asarray(context, dtype=np.float64)
            return self.act(c[None])[0] + chol @ self.rng.standard_normal(self.weight_dim)

        episodes = collector.collect(
            sample, self.config.episodes_per_iteration, seed=int(seeds.generate_state(1)[0])
        )
        return np.concatenate([episodes.contexts, episodes.weights, episodes.returns[:, None]], 1)

    def start(self, collector: Collector) -> list[Stats]:
        """Nothing happens before the first iteration (the :class:`~et_agent.loop.Agent` API)."""
        return []

    def train_iteration(self, collector: Collector) -> list[Stats]:
        """Collect one batch, refit the surrogate, update ``pi``; ``[stats]`` of the iteration."""
        batch = self.collect(collector)
        if not np.isfinite(batch[:, -1]).all():
            raise ValueError("CMORE: the batch's returns contain NaN or inf")
        self.pool = np.concatenate([self.pool, batch])[-self.config.pool_size :]
        surrogate = self.fit_surrogate(self.pool)
        stats = self.update(surrogate, batch[:, : self.context_dim])
        self.iteration += 1
        return [{"return_mean": float(batch[:, -1].mean()), **stats}]

    def fit_surrogate(self, pool: np.ndarray) -> Surrogate:
        """Ridge fit of the quadratic model on ``pool`` rows ``(c, w, R)`` (step 2)."""
        n_c, d = self.context_dim, self.weight_dim
        c, w, returns = pool[:, :n_c], pool[:, n_c : n_c + d], pool[:, -1]
        # Whitened weights z = L^{-1} (w - K c - k), Q = L L^T: a model quadratic in z is
        # quadratic in (c, w), so the fit is mapped back exactly below.
        chol = np.linalg.cholesky(self.Q)
        z = np.linalg.solve(chol, (w - self.act(c)).T).T
        upper = np.triu_indices(d)
        cu = np.triu_indices(n_c)
        features = np.concatenate(
            [
                np.ones((len(pool), 1)),
                c,
                z,
                z[:, upper[0]] * z[:, upper[1]],
                (z[:, :, None] * c[:, None, :]).reshape(len(pool), -1),
                c[:, cu[0]] * c[:, cu[1]],
            ],
            axis=1,
        )
        std = returns.std()
        targets = (returns - returns.mean()) / (std if std > 0 else 1.0)
        gram = features.T @ features + self.config.ridge * len(pool) * np.eye(features.shape[1])
        beta = np.linalg.solve(gram, features.T @ targets)
        i = 1 + n_c
        a_z, i = beta[i : i + d], i + d
        quad = beta[i : i + len(upper[0])]
        i += len(upper[0])
        B_z = beta[i : i + d * n_c].reshape(d, n_c)
        A_z = np.zeros((d, d))
        A_z[upper] = quad
        A_z = 0.5 * (A_z + A_z.T)  # z^T A_z z with the off-diagonal coefficient split in two
        # Concave model: eigenvalues clipped to <= -concavity * the largest magnitude, else the
        # update grows the covariance along every direction of positive or flat curvature.
        eigenvalues, vectors = np.linalg.eigh(A_z)
        cap = -self.config.concavity * max(float(np.abs(eigenvalues).max()), 1e-12)
        A_z = (vectors * np.minimum(eigenvalues, cap)) @ vectors.T
        # Back to w: z = M (w - m(c)), M = L^{-1}, m(c) = K c + k.
        M = np.linalg.inv(chol)
        A = M.T @ A_z @ M
        B = M.T @ B_z - 2.0 * A @ self.K
        a = M.T @ a_z - 2.0 * A @ self.k
        return Surrogate(A=A, B=B, a=a)

    def update(self, model: Surrogate, contexts: np.ndarray) -> dict[str, float]:
        """The closed-form KL- and entropy-bounded update of ``pi`` (step 3)."""
        cfg = self.config
        Q_inv = np.linalg.inv(self.Q)
        means = self.act(contexts)
        _, logdet_2piQ = np.linalg.slogdet(2 * math.pi * self.Q)
        old_entropy = self.entropy()
        beta = cfg.entropy_gamma * (old_entropy - cfg.entropy_floor) + cfg.entropy_floor
        linear = contexts @ model.B.T + model.a  # (N, d)

        def parts(eta: float, omega: float):
            precision = eta * Q_inv - 2.0 * model.A
            try:
                chol = np.linalg.cholesky(precision)
            except np.linalg.LinAlgError:
                return None
            F = np.linalg.inv(precision)
            F = 0.5 * (F + F.T)
            f = eta * means @ Q_inv + linear
            return F, f, 2.0 * np.log(np.diag(chol)).sum()

        def dual(log_params: np.ndarray) -> float:
            eta, omega = np.exp(log_params)
            found = parts(eta, omega)
            if found is None:
                return 1e20
            F, f, logdet_precision = found
            d = self.weight_dim
            quad = np.einsum("ni,ij,nj->n", f, F, f) - eta * np.einsum(
                "ni,ij,nj->n", means, Q_inv, means
            )
            logdet_F = -logdet_precision
            return float(
                eta * cfg.kl_bound
                - omega * beta
                + 0.5 * quad.mean()
                - 0.5 * eta * logdet_2piQ
                + 0.5 * (eta + omega) * (d * math.log(2 * math.pi * (eta + omega)) + logdet_F)
            )

        start = np.log([max(1.0, 2.0 * np.linalg.eigvalsh(model.A).max() * self.Q.max()), 1.0])
        while dual(start) >= 1e20:
            start[0] += 1.0
        result = scipy.optimize.minimize(
            dual, start, method="L-BFGS-B", bounds=[(-20.0, 20.0), (-20.0, 20.0)]
        )
        eta, omega = np.exp(result.x)
        F, _, _ = parts(eta, omega)
        old = (self.K.copy(), self.k.copy(), self.Q.copy())
        self.K = F @ (eta * Q_inv @ self.K + model.B)
        self.k = F @ (eta * Q_inv @ self.k + model.a)
        self.Q = (eta + omega) * F
        self.Q = 0.5 * (self.Q + self.Q.T)
        return {
            "eta": float(eta),
            "omega": float(omega),
            "kl": self._mean_kl(old, contexts),
            "entropy": self.entropy(),
        }

    def _mean_kl(self, old: tuple[np.ndarray, ...], contexts: np.ndarray) -> float:
        """``E_c KL(pi || pi_old)`` over ``contexts``."""
        K, k, Q = old
        Q_inv = np.linalg.inv(Q)
        diff = self.act(contexts) - (contexts @ K.T + k)
        mahalanobis = np.einsum("ni,ij,nj->n", diff, Q_inv, diff).mean()
        trace = np.trace(Q_inv @ self.Q)
        logdets = np.linalg.slogdet(Q)[1] - np.linalg.slogdet(self.Q)[1]
        return float(0.5 * (trace - self.weight_dim + logdets + mahalanobis))

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (tensors and plain values)."""
        return {
            "config": asdict(self.config),
            "K": torch.from_numpy(self.K.copy()),
            "k": torch.from_numpy(self.k.copy()),
            "Q": torch.from_numpy(self.Q.copy()),
            "pool": torch.from_numpy(self.pool.copy()),
            "rng": repr(self.rng.bit_generator.state),
            "iteration": self.iteration,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the saved config must equal this learner's."""
        if state.get("config") != asdict(self.config):
            raise ValueError(
                "CMORE.load_state_dict: the checkpoint was made with another config "
                f"({state.get('config')} != {asdict(self.config)})"
            )
        self.K, self.k, self.Q = (state[n].numpy().copy() for n in ("K", "k", "Q"))
        self.pool = state["pool"].numpy().copy()
        self.rng.bit_generator.state = ast.literal_eval(state["rng"])
        self.iteration = int(state["iteration"])
