"""Type stubs of the native module ``ilc._ilc``."""
from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]

def run_json(config: Union[str, PathLike[str]], out: Optional[Union[str, PathLike[str]]] = None) -> str:
    """The summary of ``ilc run CONFIG`` as JSON text (``ilc.run`` parses it)."""

__version__: str

class StateSpace:
    """x⁺ = A x + B u (discrete, ``dt`` given) or ẋ = A x + B u (continuous), y = C x + D u.

    ``StateSpace(A, B, C, D=None, dt=None)``, or ``StateSpace(sys)`` from any object with
    ``A``, ``B``, ``C``, ``D`` and ``dt`` attributes (python-control's ``StateSpace``,
    scipy.signal's ``StateSpace``/``dlti``; dt = None or 0 is continuous, dt = True is refused:
    give ``dt=``), or from a single-input single-output transfer function with ``num`` and
    ``den`` (python-control, scipy.signal). Pickles; ``.A .B .C .D .dt`` give it back."""

    def __init__(
        self,
        a: Any,
        b: Optional[ArrayLike] = None,
        c: Optional[ArrayLike] = None,
        d: Optional[ArrayLike] = None,
        dt: Optional[float] = None,
    ) -> None: ...
    @property
    def A(self) -> Array: ...
    @property
    def B(self) -> Array: ...
    @property
    def C(self) -> Array: ...
    @property
    def D(self) -> Array: ...
    @staticmethod
    def double_integrator_2d(velocity_gain: float = 1.0) -> "StateSpace":
        """The seed's planar double integrator (continuous; 4 states, 2 inputs, 2 outputs)."""
    def discretize(self, dt: float, method: str = "zoh") -> "StateSpace":
        """The discrete model for sample time ``dt``: ``"zoh"`` or ``"forward_euler"`` (the
        TOML's ``discretization`` values; ``"euler"`` is an alias of ``"forward_euler"``)."""
    @property
    def n_states(self) -> int: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def dt(self) -> Optional[float]: ...

def lift(sys: StateSpace, n: int, x0: Optional[Sequence[float]] = None) -> Tuple[Array, Array]:
    """(G, d): the dense lifted matrix (N·p × N·m, time-major) and the free response of x0,
    so that the lifted output over the trial's window is y = G u + d."""

class Nominal:
    """The nominal model a law is designed on: a discrete model, the trial length N and x0."""

    def __init__(self, sys: StateSpace, n: int, x0: Optional[Sequence[float]] = None) -> None: ...
    @property
    def n_steps(self) -> int: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def input_limit(self) -> Optional[List[float]]:
        """A config's ``[plant.actual] input_limit`` per input channel, the machine's actuator
        limit (None: none declared, or not a config's model): pass it to ``TrialLoop``."""
    @property
    def first_output_step(self) -> int:
        """The first output step of the trial's window (the relative degree)."""
    @staticmethod
    def from_config(config: Union[str, "PathLike[str]"]) -> "Nominal":
        """The nominal model of a config as ``ilc run`` designs on it (linear, a feedback
        loop, or a nonlinear plant such as ``kind = "unicycle"``, which ``newton`` needs),
        with the config's ``reference``, ``u0`` and actual plant (``plant()``)."""
    @property
    def reference(self) -> Array:
        """The config's sampled reference, (output steps, p); a config's nominal model only."""
    @property
    def u0(self) -> Array:
        """The config's initial input u_0, (N, m); a config's nominal model only."""
    def plant(self) -> "SimulatedPlant":
        """The config's actual plant as a callable u -> y; a config's nominal model only."""

Plant = Callable[[Array], ArrayLike]

class Law:
    """A learning law designed by ``ilc.law``."""

    def update(
        self,
        u: ArrayLike,
        y: ArrayLike,
        reference: ArrayLike,
        plant: Optional[Plant] = None,
    ) -> Array:
        """u_{k+1} (an (N, m) array) from the trial's input u_k ((N, m) or flat), its measured
        output y_k and the reference ((N, p) or flat). ``plant`` is needed only by a law that
        runs an extra experiment (the model-free gradient)."""
    @property
    def kind(self) -> str: ...
    @property
    def iteration(self) -> int: ...
    def report_json(self) -> str:
        """What the law recorded for a run's summary, as JSON text (the basis law's
        ``feedforward``: θ with its labels and basis definition; the constrained law's
        ``qp_solves``)."""

def law(kind: str, nominal: Nominal, **keys: Any) -> Law:
    """The law of ``kind`` designed on ``nominal``, with the keys of a TOML ``[[run]]`` table
    of that kind as keyword arguments (without ``name``, ``kind`` and the common keys).

    The runner's registry parses, checks and designs it (``ilc_run::methods::law_from_keys``),
    so it is the law ``ilc run`` runs from the same keys, and a refused key has the config's
    words: ``ValueError('law "KIND": KEY: MESSAGE')``, the message of ``ilc run`` after its
    ``file:line:col: run[i].`` prefix. The kinds (``kinds()`` lists each one's keys):
    ``qp``, ``norm_optimal``, ``lqr``, ``gradient``, ``filter``, ``constrained`` and
    ``newton`` (a nonlinear model only: refused on a ``Nominal``). The keys, their defaults
    and ranges: the ``[[run]]`` rows of crates/ilc-run/README.md and the module docs of
    crates/ilc-run/src/methods/<kind>.rs.

    Values: bool, int, float, str, list/tuple (a TOML array, e.g. ``u_max=[2.0, 1.5]``) and
    dict (a TOML table); any other type is a ``ValueError`` naming the key and the type."""

def kinds() -> Dict[str, List[str]]:
    """The kinds ``law`` designs, each with its own ``[[run]]`` keys, in the registry's order:
    ``{"qp": ["solver", "gain"], ..., "newton": [...]}``."""

class TrialLoop:
    """Run, measure, update, until ‖e‖₂ ≤ tolerance or another stopping rule."""

    def __init__(
        self,
        tolerance: float = 0.01,
        max_iterations: int = 100,
        divergence_factor: Optional[float] = None,
        stall_window: Optional[int] = None,
        *,
        guard: bool = True,
        input_limit: Union[float, Sequence[float], None] = None,
        max_input_change: Union[float, Sequence[float], None] = None,
        growth: Optional[float] = None,
        patience: Optional[int] = None,
        window: Optional[int] = None,
    ) -> None:
        """The loop guards the machine by default (``guard=True``): no input beyond
        ``input_limit`` (a number or one per channel, e.g. ``Nominal.input_limit``) or
        ``max_input_change`` (per sample, between trials) is handed to the plant (a law's
        component beyond it is clipped, and ``clipped`` in the result says where), a ``u0``
        beyond the limit is refused, and the loop stops with status ``diverging`` at the first
        sustained growth of the error: ``growth`` (2) × the best so far and growing, for
        ``patience`` (3) trials in a row, or two once past 1.1 ‖e₀‖, or ``window`` (20) trials in a
        row above ``growth`` × the best, growing or not. ``guard=False``: none of it.

        ``divergence_factor`` must be finite and > 1, ``tolerance`` finite and ≥ 0, counts
        integers ≥ 0 (``ValueError`` otherwise). A stall window without progress while the
        error stands above twice its best ends ``diverging`` (the best input handed back), not
        ``stalled``."""
    def run(self, law: Law, plant: Plant, reference: ArrayLike, u0: ArrayLike) -> Dict[str, Any]:
        """Runs ``law`` on ``plant`` (any callable u → y) from ``u0``. Returns ``status``
        (``"converged"``, ``"max_iterations"``, ``"diverged"``, ``"diverging"``, ``"stalled"``,
        ``"failed"``), ``iterations``, ``trials``, ``error_norms`` (‖e_k‖₂), ``message``, the last
        ``u`` and ``y``, ``best_iteration`` and ``best_error`` (the smallest ‖e_k‖₂),
        ``stop_reason`` (why a run that did not converge or run out of iterations stopped),
        ``next_input`` (the best input, (N, m), when the guard stopped the run; else None) and
        ``clipped`` (per input the guard changed: ``trial`` or ``probe`` = (iteration, index),
        ``beyond_limit``, ``beyond_change``, ``max_requested``). An exception raised by the
        plant is re-raised, with the result so far as its ``ilc_outcome`` attribute.

        Signals are time-major: ``u0`` is (N, m), ``reference`` and the plant's output
        (N_out, p), row k being step k (of the output window for y: y[k] is the output at step
        k + ``Nominal.first_output_step``), or flat. A channel-major (p, N) array — e.g.
        python-control's ``forced_response(...).outputs`` — is refused with the fix (``.T``);
        a square one cannot be told apart and is read time-major. ``u0`` and ``reference``
        must be finite (checked before the first trial); a NaN in a measurement ends the run
        ``diverged`` with the history kept. Ctrl-C is honoured after every trial."""

class SimulatedPlant:
    """A simulated discrete model as a plant callable: u ((N, m) or flat) → y ((N, p))."""

    def __call__(self, u: ArrayLike) -> Array: ...
    @property
    def trials(self) -> int: ...

def simulate_plant(sys: StateSpace, n: int, x0: Optional[Sequence[float]] = None) -> SimulatedPlant:
    """The simulated plant of a discrete model over N steps from x0."""
