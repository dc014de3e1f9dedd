"""Open-loop sine and CPG controllers (SPEC §6), as pure functions from parameters to a whole
episode's joint targets.

Both controllers are open loop, so the (control calls × hinges) target array is computed before
the episode is simulated. Start at episode_targets; sine_targets and cpg_targets implement the
two formulas of SPEC §6 (cpg_pairs: which hinges the CPG couples, as Revolve2's CPG network did);
control_steps says when the calls happen (SPEC §3, Revolve2's loop).
Rows are control calls k = 0, 1, … (call k happens at t ≈ 0.05·(k+1) s),
columns are physical hinges in depth-first pre-order of the body tree (the actuator order of
simulation.py). Parameters are 3 per physical hinge, in [0, 1]; the two copies of a mirrored
genotype hinge carry the same values (hinge_params expands a genotype-ordered vector).

    >>> import numpy as np
    >>> sine_targets(np.array([[0.5, 0.0, 0.5]]), np.array([False]), False, 3).round(4).ravel()
    array([0.    , 0.0993, 0.1947])
"""

import math
from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType

import numpy as np

CONTROL_PERIOD = 0.05  # s; control at 20 Hz, first call at t ≈ CONTROL_PERIOD (Revolve2: 1.0 / 20, the same double)
PAPER_TIMESTEP = 0.001  # s; the MuJoCo step of the paper's runs (SPEC §2): control instants are counted in it
SINE_FREQUENCY = 4.0  # rad/s; F, so the phase advances 0.2 rad per control call
JOINT_LIMIT = 1.047197551  # rad; targets are clipped to ±JOINT_LIMIT (SPEC's literal, not math.pi / 3)
N_PARAMS = 3  # controller parameters per genotype hinge, each in [0, 1]: sine (a, p, o), CPG three weights
CPG_WEIGHT_RANGE = 4.0  # w = 8p − 4 ∈ [−4, 4]
CPG_INITIAL_X = 0.5 * math.sqrt(2.0)  # x_i = +½√2 at the start (Revolve2's make_uniform_state(½√2) …
CPG_INITIAL_Y = -0.5 * math.sqrt(2.0)  # … masks the y half with −1; the paper says both start at ½√2)
SAMPLE_PERIOD = 0.2  # s; core position recorded at 5 Hz (Revolve2: 1.0 / 5, the same double)
PAPER_DURATION = 30.0  # s; one evaluation's episode in the paper (SPEC §3)


### The episode's clock (SPEC §2–3): physics step, control calls and trajectory samples
# Here rather than in simulation.py, which loads MuJoCo: evolution.Config checks --physics and --duration
# with them, and analysis.py reads Configs without MuJoCo.

@dataclass(frozen=True)
class Physics:
    timestep: float  # s
    integrator: str  # MJCF <option integrator>

    @property
    def steps_per_call(self) -> int:
        """Simulation steps per control period."""
        steps = round(CONTROL_PERIOD / self.timestep)
        assert math.isclose(steps * self.timestep, CONTROL_PERIOD), "timestep must divide 0.05 s"
        return steps


PHYSICS = MappingProxyType({  # read-only: the settings a run may name (--physics), recorded in its file
    "paper": Physics(timestep=PAPER_TIMESTEP, integrator="RK4"),  # SPEC §2; no "fast": see python bench.py physics
})


def valid_duration(duration_s: float) -> bool:
    """An episode must last a positive whole number of trajectory samples (SAMPLE_PERIOD)."""
    samples = duration_s / SAMPLE_PERIOD
    return math.isfinite(samples) and round(samples) >= 1 and math.isclose(samples, round(samples))


### When the controller is called (SPEC §3)
# Revolve2's simulate_scene (simulators/mujoco_simulator/_simulate_scene.py) runs
#     while data.time < duration:
#         if data.time >= last_control + CONTROL_PERIOD:
#             last_control = floor(data.time / CONTROL_PERIOD) * CONTROL_PERIOD;  call the controller
#         (the same test with int() for the 5 Hz samples);  mj_step
# and mj_step (RK4 too) advances data.time by `time += timestep` in double precision. The floating-point
# comparisons put a few calls one step early or late (49- and 51-step gaps), and for some durations
# the loop makes one step more than duration/timestep. Which steps fire depends only on the duration
# and the timestep, so it is replayed here once, without MuJoCo.

@lru_cache(maxsize=32)
def step_times(duration_s: float, timestep_s: float) -> tuple[float, ...]:
    """data.time before each mj_step of Revolve2's loop: 0, h, h + h, … while below the duration."""
    times, t = [], 0.0
    while t < duration_s:
        times.append(t)
        t += timestep_s  # as mj_step: d->time += m->opt.timestep
    return tuple(times)


def due_steps(times: tuple[float, ...], period: float) -> np.ndarray:
    """Indices of the steps before which Revolve2's loop fires an event of `period` (a control call
    or a sample): data.time >= last + period, then last = floor(data.time / period) · period."""
    due, last = [], 0.0
    for step, t in enumerate(times):
        if t >= last + period:
            last = math.floor(t / period) * period  # int() for the samples: the same for t >= 0
            due.append(step)
    return np.array(due, dtype=int)


@lru_cache(maxsize=32)
def control_steps(duration_s: float, timestep_s: float = PAPER_TIMESTEP) -> np.ndarray:
    """Step indices (steps taken before the call) of the control calls of an episode, as Revolve2's
    loop makes them. Read-only (cached)."""
    steps = due_steps(step_times(duration_s, timestep_s), CONTROL_PERIOD)
    steps.flags.writeable = False
    return steps


def n_control_calls(duration_s: float, timestep_s: float = PAPER_TIMESTEP) -> int:
    """Number of control calls in an episode (rows of the target array): none at t = 0 or at the end.

    >>> n_control_calls(30.0), n_control_calls(6.0), n_control_calls(10.0)
    (599, 119, 199)
    """
    return len(control_steps(duration_s, timestep_s))


def hinge_params(vector: np.ndarray, gene_ids, hinge_genes) -> np.ndarray:
    """(3·G,) parameters in gene_ids order -> (H, 3) per physical hinge (mirrored copies share)."""
    by_gene = np.asarray(vector, dtype=float).reshape(len(gene_ids), N_PARAMS)
    row = {gene: i for i, gene in enumerate(gene_ids)}
    return by_gene[[row[gene] for gene in hinge_genes]]


### Sine

def sine_targets(params: np.ndarray, mirrored: np.ndarray, alternating: bool,
                 n_calls: int) -> np.ndarray:
    """θ_k = A·sin(t_k + (P + R)) + O per hinge; A = a, P = p·2·π, O = o − 0.5, R = π for a mirrored
    copy under the alternating phase flag, t_0 = 0 and t_{k+1} = t_k + 0.05·4 (the fork's sine brain
    adds dt·FREQUENCY after each call). Computed in the fork's order of operations, with the C
    library's sin (math.sin), so that its targets are the fork's bit for bit. Returns (n_calls, H)."""
    params = np.asarray(params, dtype=float).reshape(-1, N_PARAMS)  # (H, 3)
    A, P, O = params[:, 0], params[:, 1] * 2 * math.pi, params[:, 2] - 0.5
    R = np.where(np.asarray(mirrored, dtype=bool) & bool(alternating), math.pi, 0.0)  # (H,)
    step = CONTROL_PERIOD * SINE_FREQUENCY  # rad per call: 0.05 · 4 = 0.2
    t = np.add.accumulate(np.concatenate([[0.0], np.full(max(n_calls - 1, 0), step)]))[:n_calls]  # 0, 0.2, 0.2 + 0.2, …
    phase = P + R  # (H,)
    sine = np.array([[math.sin(t_k + phase_i) for phase_i in phase] for t_k in t]).reshape(n_calls, len(phase))
    return np.clip(A * sine + O, -JOINT_LIMIT, JOINT_LIMIT)


### CPG (SPEC §6: as the authors' code and Revolve2's CPG network ran it)
# Revolve2's active_hinges_to_cpg_network_structure_neighbor connects every hinge with the hinges among
# Module.neighbours(within_range=2); that routine's second hop looks up the children of the hinge it
# started from, not of the module it reached, so it finds the hinge's children, parent and grandparent
# only. Hence the rule below: parent/child and grandparent/grandchild in the physical module tree,
# bricks and the core being tree nodes, siblings and cousins never. The authors' cpg_brain.py gives a
# pair the weight of its lower-numbered hinge (the ancestor: hinges are numbered in pre-order), its
# first-neighbour weight if one is the other's parent, its second-neighbour weight otherwise.

def cpg_pairs(tree: dict) -> list[tuple[int, int, int]]:
    """Connected pairs (i, j, c) of a body tree's physical hinges, numbered in depth-first pre-order
    (children in dict order, simulation.py's actuator order): hinge i is hinge j's parent (c = 1) or
    grandparent (c = 2) in the module tree. Sorted; i < j always (an ancestor comes first).

    >>> leaf = {"type": "hinge"}
    >>> brick = {"type": "brick", "children": {"left": leaf, "right": {"type": "hinge", "children": {"attachment": leaf}}}}
    >>> core = {"type": "core", "children": {"front": {"type": "hinge", "children": {"attachment": brick}}, "back": leaf}}
    >>> cpg_pairs(core)  # hinge 0 on the core's front, 1 and 2 on its brick, 3 on 2, 4 on the core's back
    [(0, 1, 2), (0, 2, 2), (2, 3, 1)]
    """
    pairs, n_hinges = [], 0
    stack = [(tree, ())]  # (node, hinge numbers of its parent and grandparent, None for a brick or the core)
    while stack:
        node, ancestors = stack.pop()
        number = None
        if node["type"] == "hinge":
            number, n_hinges = n_hinges, n_hinges + 1
            pairs += [(i, number, c) for c, i in enumerate(ancestors, start=1) if i is not None]
        children = list(node.get("children", {}).values())
        stack += [(child, (number, *ancestors[:1])) for child in reversed(children)]  # first child on top
    return sorted(pairs)


def cpg_weights(params: np.ndarray, pairs) -> np.ndarray:
    """The (2H, 2H) matrix W of ds/dt = W·s, s = (x_0 … x_{H−1}, y_0 … y_{H−1}), for the connected
    pairs (i, j, c) of cpg_pairs."""
    w = 2.0 * CPG_WEIGHT_RANGE * np.asarray(params, dtype=float).reshape(-1, N_PARAMS) - CPG_WEIGHT_RANGE  # (H, 3)
    H = len(w)
    W = np.zeros((2 * H, 2 * H))
    x, y = np.arange(H), H + np.arange(H)
    W[x, y] = w[:, 0]  # internal oscillator: x_i driven by y_i …
    W[y, x] = -w[:, 0]  # … and y_i by −x_i
    for i, j, c in pairs:  # the ancestor i's first- (c = 1) or second-neighbour (c = 2) weight
        W[x[i], x[j]] = w[i, c]
        W[x[j], x[i]] = -w[i, c]
    return W


def rk4_step(W: np.ndarray, s: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge–Kutta step of ds/dt = W·s."""
    k1 = W @ s
    k2 = W @ (s + 0.5 * h * k1)
    k3 = W @ (s + 0.5 * h * k2)
    k4 = W @ (s + h * k3)
    return s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def cpg_states(W: np.ndarray, n_calls: int, clip: bool = True) -> np.ndarray:
    """States after each control call's RK4 step (clipped to [−1, 1]): (n_calls, 2H)."""
    H = len(W) // 2
    s = np.concatenate([np.full(H, CPG_INITIAL_X), np.full(H, CPG_INITIAL_Y)])
    states = np.empty((n_calls, len(W)))
    for k in range(n_calls):
        s = rk4_step(W, s, CONTROL_PERIOD)
        if clip:
            s = np.clip(s, -1.0, 1.0)
        states[k] = s
    return states


def cpg_targets(params: np.ndarray, pairs, n_calls: int) -> np.ndarray:
    """Target_i = x_i · JOINT_LIMIT at every control call, x after the call's step. Returns (n_calls, H)."""
    H = len(np.asarray(params).reshape(-1, N_PARAMS))
    return cpg_states(cpg_weights(params, pairs), n_calls)[:, :H] * JOINT_LIMIT


### Both

def episode_targets(controller: str, params: np.ndarray, body, alternating: bool,
                    n_calls: int) -> np.ndarray:
    """The whole episode's (n_calls, H) targets for `body`: the sine uses .hinges[i].mirrored, the CPG
    the physical tree .tree (its hinges in the order of .hinges)."""
    if controller == "sine":
        mirrored = np.array([hinge.mirrored for hinge in body.hinges], dtype=bool)
        return sine_targets(params, mirrored, alternating, n_calls)
    if controller == "cpg":
        return cpg_targets(params, cpg_pairs(body.tree), n_calls)
    raise ValueError(f"unknown controller {controller!r} (expected 'sine' or 'cpg')")


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("controllers.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
