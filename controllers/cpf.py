"""Cooperative path following (Chapter 4): graphs and the speed-correction laws.

Coordination state gamma_i = s_i / L_i (Eq. 4.2), kept unwrapped on closed paths so that a lap
is never mistaken for an error. The correction v_c,i = -k_xi,i tanh(eps_i) uses the
coordination error in one of two units (the thesis code's and the text's):

- ``"metres"`` (the default): eps_i = L_i (gamma_i - mean_j gamma_j), a distance along vehicle
  i's own path. This is what the thesis's code does and what its figures show; it makes k_xi a
  speed-per-metre-of-lag gain that does not shrink with the path length.
- ``"normalised"``: eps_i = gamma_i - mean_j gamma_j as printed in Eqs. 4.3-4.12; on paths of
  ~150 m the correction is then a few mm/s and coordination takes far longer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import ConfigError

ERROR_UNITS = ("metres", "normalised")
CONTINUOUS_FORMS = ("tanh", "code")


class Graph:
    """An undirected communication graph given by its adjacency matrix (Section 4.1.1).

    Attributes:
        adjacency: (N, N) symmetric, non-negative, zero diagonal.
        degree: (N,) row sums D_ii.
        inv_degree: (N,) 1 / D_ii (0 for an isolated vehicle).
        laplacian: L = D - A.
        normalised_laplacian: L_D = D^-1 (D - A) (Eq. 4.1); rows of isolated nodes are zero.
        eigenvalues: sorted eigenvalues of L (lambda_1 = 0 <= lambda_2 <= ... <= lambda_N).
    """

    def __init__(self, adjacency: np.ndarray) -> None:
        """Validate and derive the matrices.

        Args:
            adjacency: (N, N) array-like.

        Raises:
            ConfigError: not square, not symmetric, negative or non-finite entries, self-loops.
        """
        a = np.array(adjacency, dtype=float)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
            raise ConfigError(f"adjacency matrix must be square and non-empty, got shape {a.shape}")
        if not np.isfinite(a).all() or (a < 0).any():
            raise ConfigError("adjacency matrix entries must be finite and >= 0")
        if not np.array_equal(a, a.T):
            i, j = np.argwhere(a != a.T)[0]
            raise ConfigError(f"adjacency matrix is not symmetric: a[{i},{j}] = {a[i, j]} but "
                              f"a[{j},{i}] = {a[j, i]} (links are two-way)")
        if np.any(np.diag(a) != 0):
            raise ConfigError("adjacency matrix must have a zero diagonal (no self-links)")
        self.adjacency = a
        self.degree = a.sum(axis=1)
        self.laplacian = np.diag(self.degree) - a
        self.inv_degree = np.divide(1.0, self.degree, out=np.zeros_like(self.degree), where=self.degree > 0)
        self.normalised_laplacian = self.inv_degree[:, None] * self.laplacian
        self.eigenvalues = np.sort(np.linalg.eigvalsh(self.laplacian))

    @classmethod
    def complete(cls, n: int) -> Graph:
        """The fully connected graph of n vehicles."""
        return cls(np.ones((n, n)) - np.eye(n))

    @property
    def size(self) -> int:
        """Number of vehicles N."""
        return len(self.adjacency)

    @property
    def lambda2(self) -> float:
        """Algebraic connectivity (0 when disconnected)."""
        return float(self.eigenvalues[1]) if self.size > 1 else 0.0

    @property
    def lambda_n(self) -> float:
        """Largest Laplacian eigenvalue."""
        return float(self.eigenvalues[-1])

    @property
    def connected(self) -> bool:
        """True when every vehicle can reach every other (lambda_2 > 0)."""
        return self.size == 1 or self.lambda2 > 1e-9

    def neighbours(self, i: int) -> np.ndarray:
        """Indices j with a_ij > 0."""
        return np.flatnonzero(self.adjacency[i] > 0)

    def require_connected(self, what: str) -> None:
        """Raise a clear error when the graph is disconnected."""
        if not self.connected:
            raise ConfigError(f"{what}: the communication graph is disconnected "
                              f"(lambda_2 = {self.lambda2:.3g}); coordination cannot converge")


@dataclass(frozen=True)
class CPFParams:
    """Parameters of one network's speed-correction law.

    Attributes:
        speed_profiles: (N,) v_p [m/s].
        gains: (N,) k_xi > 0, the bound on each correction [m/s].
        lengths: (N,) path lengths L_i [m].
        error_units: "metres" or "normalised" (see the module docstring).
        continuous_form: the continuous law's form: "tanh", v_d = v_p - k tanh(eps) (Eq. 4.7),
            or "code", v_d = v_p - k L tanh(gamma_i - mean_j gamma_j), the normalised error in
            the tanh and the path length outside it (the thesis code's continuous CPF, whose
            correction reaches k L rather than k).
    """

    speed_profiles: tuple[float, ...]
    gains: tuple[float, ...]
    lengths: tuple[float, ...]
    error_units: str = "metres"
    continuous_form: str = "tanh"

    def __post_init__(self) -> None:
        for name in ("speed_profiles", "gains", "lengths"):  # plain floats, whatever came in
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        n = len(self.speed_profiles)
        if len(self.gains) != n or len(self.lengths) != n:
            raise ConfigError("cpf: speed_profiles, gains and lengths must have one entry per vehicle")
        for name, vals in (("gains", self.gains), ("lengths", self.lengths)):
            for i, g in enumerate(vals):
                if not (math.isfinite(g) and g >= 0):
                    raise ConfigError(f"cpf.{name}[{i}] = {g} must be a finite number >= 0")
        if any(length == 0 for length in self.lengths):
            raise ConfigError("cpf.lengths must be > 0")
        if self.error_units not in ERROR_UNITS:
            raise ConfigError(f"cpf.error_units = {self.error_units!r}: expected one of {ERROR_UNITS}")
        if self.continuous_form not in CONTINUOUS_FORMS:
            raise ConfigError(f"cpf.continuous_form = {self.continuous_form!r}: expected one of {CONTINUOUS_FORMS}")

    def require_network(self, graph: Graph, what: str) -> None:
        """One entry per vehicle of a connected graph, or a clear error."""
        if graph.size != len(self.speed_profiles):
            raise ConfigError(f"{what}: graph has {graph.size} vehicles, parameters {len(self.speed_profiles)}")
        graph.require_connected(what)

    def scale(self) -> np.ndarray:
        """Per-vehicle factor from a gamma error to the law's error unit."""
        return np.array(self.lengths) if self.error_units == "metres" else np.ones(len(self.lengths))


class ContinuousCPF:
    """CPF with continuous communication (Eqs. 4.1-4.7): v_d = v_p - k_xi tanh(eps),
    eps = L_D gamma (scaled by L_i in metres mode).

    Attributes:
        graph: the network.
        params: the law's parameters.
    """

    def __init__(self, graph: Graph, params: CPFParams) -> None:
        """Check the graph and the sizes.

        Raises:
            ConfigError: disconnected graph or mismatched sizes.
        """
        params.require_network(graph, "continuous CPF")
        self.graph, self.params = graph, params
        self._vp = np.array(params.speed_profiles, dtype=float)
        self._k = np.array(params.gains, dtype=float)
        self._scale = params.scale()
        self._e = np.zeros(len(params.speed_profiles))

    def command(self, gamma: np.ndarray | list[float]) -> tuple[list[float], list[float]]:
        """Desired speeds for the current coordination states.

        Args:
            gamma: (N,) unwrapped coordination states.

        Returns:
            (v_d [m/s], eps in the law's unit), each a list of N floats.
        """
        e = self.graph.normalised_laplacian @ np.asarray(gamma, dtype=float)
        self._e = e
        if self.params.continuous_form == "code":  # v_p - k L tanh(e): the thesis code's
            return (self._vp - self._k * np.array(self.params.lengths) * np.tanh(e)).tolist(), e.tolist()
        eps = self._scale * e
        return (self._vp - self._k * np.tanh(eps)).tolist(), eps.tolist()

    def code_speed_rate(self, speed: list[float]) -> list[float]:
        """The rate of the desired speeds as the thesis code computes it and feeds its path
        followers' delta (``CPFContinuousController.vd_dot``): -k_i sech^2(e_i) (L_D v)_i, with e
        the last :meth:`command`'s error in gamma units and v the speeds commanded."""
        lv = self.graph.normalised_laplacian @ np.asarray(speed, dtype=float)
        return (-self._k / np.cosh(self._e) ** 2 * lv).tolist()

