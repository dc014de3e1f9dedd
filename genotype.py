"""Body genotype: a direct tree encoding with enforced left/right symmetry (SPEC §5), its
mutations, its development into the body tree that simulation.py builds (SPEC §1-2), and the
tree edit distance and the authors' top-down distance between genotypes (SPEC §11).

Start reading at `develop`: it walks the genotype breadth-first, gives every module a frame
(a rotation matrix on the integer grid, core frame = robot frame) and a grid cell, builds the
second copy of every mirrored-pair node as the reflection y -> -y of the first, and only then
names the physical face and roll (`attach`) that realise each frame in the body-tree vocabulary
of data/penguin.json. `mutate` and `random_genotype` are the evolutionary operators. `check_genotype`
and `check_tree` refuse bodies no operator makes (from_json checks every genotype it reads).

    rng = np.random.default_rng(1)
    parent = random_genotype(rng)
    child = mutate(parent, rng, "sine")  # the body mutations depend on the controller
    body = develop(child)            # body.tree -> simulation.compile_robot, body.hinges -> controllers
    tree_edit_distance(parent, child)

Gene identities: every genotype hinge carries `gene`, an int that never changes once drawn.
A genotype also carries `next_gene`, a counter that only grows along a lineage: a new hinge
takes `next_gene` and increments it; offspring inherit the counter. A removed id is therefore
never handed out again in the lineage, so an id present in both parent and child is the same
hinge, and a child's new hinge has an id the parent never had.
"""
import json
import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

### Numbers of SPEC §5

MAX_MODULES = 20  # modules placed, core included (paper); also the genotype size limit of a mutation
INITIAL_SIZE = (15, 20)  # random initial body: target size drawn uniformly from 15..20 modules
P_BRICK = 0.7  # random-walk add: brick with p = 0.7, else hinge
HINGE_ROTATIONS = (0.0, math.pi / 2)  # rad; 0: the child pitches up and down, π/2: it swings sideways
SINE_BODY_MUTATION_P = {"add": 0.45, "remove": 0.45, "phase": 0.10}
CPG_BODY_MUTATION_P = {"add": 0.5, "remove": 0.5}  # the phase flag has no effect on a CPG: no clones
BODY_MUTATION_P = {"sine": SINE_BODY_MUTATION_P, "cpg": CPG_BODY_MUTATION_P}  # by controller
MAX_EDITS = 3  # add / remove: k ∈ {1, 2, 3} (paper: "up to 3")
PARAM_SIGMA = 0.1  # controller mutation: Gaussian noise on every parameter, clipped to [0, 1]
N_PARAMS = 3  # controller parameters per genotype hinge

### Genotype slots, named in the robot frame

PAIR = "sides"  # the mirrored-pair slot: its node is built twice, left copy first
CORE_SLOTS = ("front", "back", PAIR)
CENTRAL_BRICK_SLOTS = ("front", "up", "down", PAIR)
BRICK_SLOTS = ("front", "left", "right", "up", "down")  # brick off the mirror plane
HINGE_SLOTS = ("attachment",)
SLOT_ORDER = ("front", "back", "left", "right", "up", "down", PAIR, "attachment")  # canonical child order


@dataclass(frozen=True)
class Node:
    """One genotype module. Children are (slot, node) pairs in SLOT_ORDER."""

    type: str  # "core" | "brick" | "hinge"
    rotation: float = 0.0  # rad; hinges 0 or π/2, bricks and core 0
    gene: int | None = None  # hinges: stable identity of the controller parameters
    params: tuple[float, ...] | None = None  # hinges: N_PARAMS values in [0, 1]
    children: tuple[tuple[str, "Node"], ...] = ()

    def child(self, slot: str) -> "Node | None":
        return dict(self.children).get(slot)


@dataclass(frozen=True)
class Genotype:
    body: Node  # type "core"
    alternating: bool  # the core's phase flag: True = mirrored copies get phase offset π (sine only)
    next_gene: int  # identity of the next new hinge; only grows along a lineage


def slots(node_type: str, central: bool) -> tuple[str, ...]:
    """Genotype slots of a node; `central` = on the mirror plane (not below a mirrored pair)."""
    if node_type == "core":
        return CORE_SLOTS
    if node_type == "hinge":
        return HINGE_SLOTS
    return CENTRAL_BRICK_SLOTS if central else BRICK_SLOTS


def _walk(node: Node, central: bool = True, path: tuple[str, ...] = ()):
    """Yield (path, node, central) for every node in depth-first pre-order."""
    yield path, node, central
    for slot, child in node.children:
        yield from _walk(child, central and slot != PAIR, path + (slot,))


def _subtree(node: Node, path: tuple[str, ...]) -> Node:
    for slot in path:
        node = node.child(slot)
    return node


def _ordered(children: dict) -> tuple[tuple[str, Node], ...]:
    """(slot, node) pairs in SLOT_ORDER."""
    return tuple(sorted(children.items(), key=lambda item: SLOT_ORDER.index(item[0])))


def _replace(node: Node, path: tuple[str, ...], subtree: Node | None) -> Node:
    """Copy of `node` with the subtree at `path` replaced (None: removed)."""
    if not path:
        return subtree
    slot, rest = path[0], path[1:]
    children = dict(node.children)
    new_child = _replace(children[slot], rest, subtree) if rest else subtree
    if new_child is None:
        children.pop(slot, None)
    else:
        children[slot] = new_child
    return replace(node, children=_ordered(children))


def genotype_size(genotype: Genotype) -> int:
    """Modules the genotype describes: core 1, central nodes 1, nodes below a mirrored pair 2."""
    return sum(1 if central else 2 for _, _, central in _walk(genotype.body))


def params_of(genotype: Genotype) -> dict[int, tuple[float, ...]]:
    """The genotype's own controller parameters, keyed by gene identity."""
    return {node.gene: node.params for _, node, _ in _walk(genotype.body) if node.type == "hinge"}


def gene_ids(genotype: Genotype) -> tuple[int, ...]:
    """Sorted identities of the genotype's hinges: the order of the BO search space."""
    return tuple(sorted(params_of(genotype)))


def params_vector(genotype: Genotype) -> np.ndarray:
    """The genotype's controller parameters in gene_ids order, shape (N_PARAMS * H,)."""
    params = params_of(genotype)
    return np.array([params[gene] for gene in gene_ids(genotype)], dtype=float).reshape(-1)


### Variation (SPEC §5): random-walk add, remove, phase switch, controller mutation


def random_walk_add(genotype: Genotype, rng: np.random.Generator) -> Genotype:
    """Walk down from the core through uniformly drawn slots until one is empty; put a new
    brick (P_BRICK) or hinge (random rotation, fresh gene, uniform parameters) there."""
    node, central, path = genotype.body, True, ()
    while True:
        options = slots(node.type, central)
        slot = options[rng.integers(len(options))]
        child = node.child(slot)
        if child is None:
            break
        node, central, path = child, central and slot != PAIR, path + (slot,)
    if rng.random() < P_BRICK:
        leaf, next_gene = Node("brick"), genotype.next_gene
    else:
        rotation = HINGE_ROTATIONS[rng.integers(len(HINGE_ROTATIONS))]
        params = tuple(float(value) for value in rng.random(N_PARAMS))
        leaf = Node("hinge", rotation, gene=genotype.next_gene, params=params)
        next_gene = genotype.next_gene + 1
    return replace(genotype, body=_replace(genotype.body, path + (slot,), leaf), next_gene=next_gene)


def remove_node(genotype: Genotype, path: tuple[str, ...]) -> Genotype:
    """Detach the node R at `path` from its slot s on its parent P and re-attach R's children to P
    as the authors' remove does (SPEC §5), in slot order: (i) if R is a hinge, its child goes to s;
    (ii) if P is a hinge, the child in R's front goes to s; (iii) otherwise a child goes to P's slot
    of its own name. A child is re-attached only if that slot exists on P, is free and keeps the
    child on its side of the mirror plane; a child that finds no slot is dropped with its subtree."""
    parent_path, s = path[:-1], path[-1]
    parent = _subtree(genotype.body, parent_path)
    removed = parent.child(s)
    parent_central = PAIR not in parent_path
    removed_central = parent_central and s != PAIR
    children = {slot: child for slot, child in parent.children if slot != s}
    for slot, child in removed.children:
        if removed.type == "hinge" or (parent.type == "hinge" and slot == "front"):  # (i), (ii)
            target = s
        else:  # (iii)
            target = slot
        stays_on_its_side = (parent_central and target != PAIR) == (removed_central and slot != PAIR)
        if target in slots(parent.type, parent_central) and target not in children and stays_on_its_side:
            children[target] = child
    new_parent = replace(parent, children=_ordered(children))
    return replace(genotype, body=_replace(genotype.body, parent_path, new_parent))


def _mutate_body(genotype: Genotype, rng: np.random.Generator, controller: str) -> Genotype | None:
    """One body mutation, drawn with the controller's BODY_MUTATION_P: add (k random-walk adds),
    remove (k nodes, each uniform among the non-core nodes) or phase switch; None when a remove is
    drawn for a body that is only the core (nothing to remove: draw again)."""
    kinds, p = zip(*BODY_MUTATION_P[controller].items())
    kind = kinds[rng.choice(len(kinds), p=p)]
    if kind == "phase":
        return replace(genotype, alternating=not genotype.alternating)
    if kind == "remove" and not genotype.body.children:
        return None
    k = int(rng.integers(1, MAX_EDITS + 1))
    for _ in range(k):
        if kind == "add":
            genotype = random_walk_add(genotype, rng)
            continue
        paths = [path for path, _, _ in _walk(genotype.body) if path]  # every node but the core, pre-order
        if not paths:
            break
        genotype = remove_node(genotype, paths[rng.integers(len(paths))])
    return genotype


def _mutate_params(node: Node, rng: np.random.Generator) -> Node:
    """Gaussian noise (σ = PARAM_SIGMA) on every hinge parameter, clipped to [0, 1]; pre-order."""
    params = node.params
    if node.type == "hinge":
        noisy = np.clip(np.array(params) + rng.normal(0.0, PARAM_SIGMA, N_PARAMS), 0.0, 1.0)
        params = tuple(float(value) for value in noisy)
    children = tuple((slot, _mutate_params(child, rng)) for slot, child in node.children)
    return replace(node, params=params, children=children)


def mutate(parent: Genotype, rng: np.random.Generator, controller: str) -> Genotype:
    """Offspring = controller mutation, then exactly one body mutation drawn for `controller`
    ("sine" or "cpg", see BODY_MUTATION_P); a body mutation whose result describes more than
    MAX_MODULES modules (or a remove from a bare core) is discarded and drawn afresh. So a CPG
    offspring's body tree always differs from its parent's: an add adds nodes, a remove deletes."""
    mutated = replace(parent, body=_mutate_params(parent.body, rng))
    while True:
        offspring = _mutate_body(mutated, rng, controller)
        if offspring is not None and genotype_size(offspring) <= MAX_MODULES:
            return offspring


def random_genotype(rng: np.random.Generator) -> Genotype:
    """Random initial body: random-walk adds until a target size drawn uniformly from
    INITIAL_SIZE is reached. An add is kept only if it does not overshoot the target and every
    module of the result is placed by `develop` (no cell collision), so the developed body has
    exactly the target size."""
    target = int(rng.integers(INITIAL_SIZE[0], INITIAL_SIZE[1] + 1))
    genotype = Genotype(Node("core"), alternating=bool(rng.random() < 0.5), next_gene=0)
    while genotype_size(genotype) < target:
        candidate = random_walk_add(genotype, rng)
        size = genotype_size(candidate)
        if size <= target and develop(candidate).n_modules == size:
            genotype = candidate
    return genotype


### Frames on the integer grid (SPEC §1-2)
# A module's frame is a 3x3 integer rotation matrix whose columns are its local axes in the core
# frame; local +x points away from the parent. FACE_FRAMES[face] is the frame of a face in its
# module's frame (outward axis = its +x); a child's frame is the face frame rolled about that axis
# by the child's rotation. Checked against Revolve2's compiled penguin in the tests.


COS_SIN = ((1, 0), (0, 1), (-1, 0), (0, -1))  # (cos, sin) of k quarter turns, k = 0..3


def _quarter_turns(rotation: float) -> int:
    """A rotation in radians (a multiple of π/2) as a number of quarter turns, 0..3."""
    return round(rotation / (math.pi / 2)) % 4


def _rz(quarter_turns: int) -> np.ndarray:
    c, s = COS_SIN[quarter_turns % 4]
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ry(quarter_turns: int) -> np.ndarray:
    c, s = COS_SIN[quarter_turns % 4]
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _roll(rotation: float) -> np.ndarray:
    """Rotation about local +x by `rotation` rad (a multiple of π/2)."""
    c, s = COS_SIN[_quarter_turns(rotation)]
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


FACE_FRAMES = {
    "front": _rz(0), "back": _rz(2), "left": _rz(1), "right": _rz(3),
    "up": _ry(-1), "down": _ry(1), "attachment": _rz(0),
}
FACES = {  # physical faces that take children (the genotype's core slots use front, back, left and right;
    "core": ("front", "back", "left", "right", "up", "down"),  # hand-made body trees may use up and down)
    "brick": ("front", "left", "right", "up", "down"),
    "hinge": ("attachment",),
}
MIRROR = np.diag([1, -1, 1])  # y -> -y: the robot's mirror plane, and a module's local y flip


def child_frame(frame: np.ndarray, face: str, rotation: float) -> np.ndarray:
    """Frame of a child attached at `face` of a module with `frame`, rolled by `rotation`."""
    return frame @ FACE_FRAMES[face] @ _roll(rotation)


def mirror_frame(frame: np.ndarray) -> np.ndarray:
    """Frame of the reflected copy: the reflection M·R of the frame with its local y flipped
    (R' = M R M), a proper rotation. A hinge's joint axis (local y) reverses, so equal joint
    targets give mirror-image motions."""
    return MIRROR @ frame @ MIRROR


def attach(parent_type: str, parent_frame: np.ndarray, frame: np.ndarray) -> tuple[str, float]:
    """The physical face and roll (body-tree vocabulary) that give a child `frame`: the face
    pointing along the child's +x, and the roll from that face's frame to the child's."""
    for face in FACES[parent_type]:
        face_frame = parent_frame @ FACE_FRAMES[face]
        if np.array_equal(face_frame[:, 0], frame[:, 0]):
            roll = face_frame.T @ frame
            return face, COS_SIN.index((roll[1, 1], roll[2, 1])) * math.pi / 2
    raise ValueError(f"no face of a {parent_type} points along {frame[:, 0]}")


def module_poses(tree: dict) -> list[tuple[dict, tuple[int, int, int], np.ndarray]]:
    """(node, grid cell, frame) of every module of a body tree, depth-first pre-order
    (children in dict order): forward kinematics of the body-tree vocabulary."""
    poses = []

    def visit(node, cell, frame):
        poses.append((node, tuple(int(v) for v in cell), frame))
        for face, child in node.get("children", {}).items():
            frame_of_child = child_frame(frame, face, child["rotation"])
            visit(child, np.add(cell, frame_of_child[:, 0]), frame_of_child)

    visit(tree, (0, 0, 0), np.eye(3, dtype=int))
    return poses


### Development (SPEC §5)


@dataclass(frozen=True)
class Hinge:
    """One physical hinge: its genotype hinge, whether it is the mirrored copy, its grid cell."""

    gene: int
    mirrored: bool
    cell: tuple[int, int, int]


@dataclass(frozen=True)
class Body:
    tree: dict  # penguin.json vocabulary, plus "gene" on every hinge node
    hinges: tuple[Hinge, ...]  # depth-first pre-order of `tree`: simulation.py's actuator order
    n_modules: int  # placed modules, core included


@dataclass(frozen=True)
class _Placed:
    """One placed copy of a genotype node."""

    node: dict  # its body-tree node
    frame: np.ndarray  # (3, 3)
    cell: tuple[int, int, int]


def _child_frames(spine, parent: _Placed, central: bool, slot: str, rotation: float) -> list:
    """Frames of the copies of the child in `slot`: [frame] for a central child, [first copy,
    mirrored copy] below a pair. Central slots name directions of the parent's `spine` frame
    (its frame without the rolls of spine hinges; local y = ±world y): front = onward, up/down
    = ±local z, sides = ±world y. Below a pair the first copy uses the genotype faces as its own
    faces and the second copy is its reflection."""
    if central and slot != PAIR:
        return [child_frame(spine, slot, rotation)]
    if central:  # the first copy goes to the robot's left (+y), whichever way the spine faces
        first = child_frame(spine, "left" if spine[1, 1] > 0 else "right", rotation)
    else:
        first = child_frame(parent.frame, slot, rotation)
    return [first, mirror_frame(first)]


def develop(genotype: Genotype) -> Body:
    """Breadth-first placement on the integer grid, one cell per module. A genotype node is
    placed (both copies of a pair node, or neither) only if its cells are free and distinct (a
    copy on y = 0 would meet its twin) and the body stays within MAX_MODULES; otherwise it and
    its subtree are skipped. So the occupied cells stay mirror-symmetric, and an off-plane
    subtree never crosses y = 0: first copies lie at y > 0, mirrored copies at y < 0."""
    root = {"type": "core", "rotation": 0.0}
    core = _Placed(root, np.eye(3, dtype=int), (0, 0, 0))
    occupied = {core.cell}
    hinge_of = {}  # id(body-tree node) -> Hinge
    queue = deque([(genotype.body, True, core.frame, [core])])  # (node, central, spine, copies)
    while queue:
        node, central, spine, copies = queue.popleft()
        for slot, child in node.children:
            frames = _child_frames(spine, copies[0], central, slot, child.rotation)
            parents = copies * (len(frames) // len(copies))  # a pair under a central node: both copies on it
            cells = [tuple(int(v) for v in np.add(p.cell, f[:, 0])) for p, f in zip(parents, frames)]
            if (occupied.intersection(cells) or len(set(cells)) < len(cells)
                    or len(occupied) + len(cells) > MAX_MODULES):
                continue
            placed = []
            for mirrored, (parent, frame, cell) in enumerate(zip(parents, frames, cells)):
                face, rotation = attach(parent.node["type"], parent.frame, frame)
                tree_node = {"type": child.type, "rotation": rotation}
                if child.type == "hinge":
                    tree_node["gene"] = child.gene
                    hinge_of[id(tree_node)] = Hinge(child.gene, bool(mirrored), cell)
                parent.node.setdefault("children", {})[face] = tree_node
                placed.append(_Placed(tree_node, frame, cell))
            occupied.update(cells)
            child_central = central and slot != PAIR
            child_spine = child_frame(spine, slot, 0.0) if child_central else None
            queue.append((child, child_central, child_spine, placed))
    hinges = tuple(hinge_of[id(n)] for n, _, _ in module_poses(root) if n["type"] == "hinge")
    return Body(root, hinges, len(occupied))


### JSON (exact round trip: Python's float repr is exact)


def _node_to_dict(node: Node) -> dict:
    data = {"type": node.type, "rotation": node.rotation}
    if node.type == "hinge":
        data["gene"] = node.gene
        data["params"] = list(node.params)
    if node.children:
        data["children"] = {slot: _node_to_dict(child) for slot, child in node.children}
    return data


def _node_from_dict(data: dict) -> Node:
    children = tuple((slot, _node_from_dict(child)) for slot, child in data.get("children", {}).items())
    params = tuple(data["params"]) if "params" in data else None
    return Node(data["type"], data["rotation"], data.get("gene"), params, children)


def to_json(genotype: Genotype) -> str:
    return json.dumps({"alternating": genotype.alternating, "next_gene": genotype.next_gene,
                       "body": _node_to_dict(genotype.body)})


def from_json(text: str) -> Genotype:
    """The genotype of a `to_json` text, checked by `check_genotype`: ValueError naming what is wrong (bad
    JSON, NaN or Infinity, nesting beyond MAX_MODULES nodes, an invalid body)."""
    data = parse_json(text, "genotype")
    if not isinstance(data, dict) or not {"alternating", "next_gene", "body"} <= data.keys():
        raise ValueError("genotype: not a JSON object with alternating, next_gene and body")
    _check_node_dicts(data["body"], NODE_KEYS, "genotype")
    genotype = Genotype(_node_from_dict(data["body"]), data["alternating"], data["next_gene"])
    check_genotype(genotype)
    return genotype


### Validation: genotypes and body trees from files (SPEC §1, §5)

NODE_KEYS = ("type", "rotation", "gene", "params", "children")  # a genotype node's JSON keys (_node_to_dict)
ROTATION_TOLERANCE = 1e-6  # rad: a body tree's rotation may be written rounded (penguin.json: 1.570796327)


def parse_json(text: str, what: str):
    """json.loads refusing NaN and Infinity, with a ValueError (not a RecursionError) for deep nesting."""
    def reject(constant):
        raise ValueError(f"{what}: {constant} is not a number JSON allows")
    try:
        return json.loads(text, parse_constant=reject)
    except RecursionError:
        raise ValueError(f"{what}: JSON nested too deeply") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"{what}: not valid JSON ({error})") from None


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_node_dicts(root, keys: tuple[str, ...] | None, what: str) -> None:
    """Iteratively (no recursion on untrusted depth): every node a dict (with only `keys`, type and rotation
    among them, if given) whose "children" is a dict of nodes, at most MAX_MODULES nodes in all (so depth
    below MAX_MODULES)."""
    stack, count = [(root, "body")], 0
    while stack:
        node, where = stack.pop()
        count += 1
        if count > MAX_MODULES:
            raise ValueError(f"{what}: more than {MAX_MODULES} modules")
        if not isinstance(node, dict):
            raise ValueError(f"{what}: {where} is not a JSON object")
        unknown = sorted(set(node) - set(keys)) if keys is not None else []
        if unknown:
            raise ValueError(f"{what}: {where} has unknown key(s) {', '.join(map(repr, unknown))}")
        if keys is not None and not {"type", "rotation"} <= node.keys():
            raise ValueError(f"{what}: {where} lacks its type or rotation")
        children = node.get("children", {})
        if not isinstance(children, dict):
            raise ValueError(f"{what}: {where}'s children are not a JSON object")
        if "params" in node and not isinstance(node["params"], list):
            raise ValueError(f"{what}: {where}'s params are not a list")
        stack += [(child, f"{where}/{slot}") for slot, child in children.items()]


def check_genotype(genotype: Genotype) -> None:
    """ValueError (naming the node, e.g. body/front/sides) unless `genotype` is one the operators could have
    made: a core root, bricks and hinges below it in their slots (slots(), in SLOT_ORDER, each once), hinge
    rotations 0 or π/2 and the others' 0, every hinge with a unique integer gene below next_gene and
    N_PARAMS finite parameters in [0, 1], no gene or parameters elsewhere, and at most MAX_MODULES modules
    (so depth below MAX_MODULES)."""
    if not isinstance(genotype, Genotype) or not isinstance(genotype.body, Node):
        raise ValueError("genotype: not a Genotype")
    if not isinstance(genotype.alternating, bool):
        raise ValueError(f"genotype: alternating is {genotype.alternating!r}, not true or false")
    next_gene = genotype.next_gene
    if isinstance(next_gene, bool) or not isinstance(next_gene, int) or next_gene < 0:
        raise ValueError(f"genotype: next_gene is {next_gene!r}, not a non-negative integer")
    genes, stack, count = set(), [(genotype.body, True, "body", True)], 0
    while stack:
        node, central, where, root = stack.pop()
        count += 1 if central else 2
        if count > MAX_MODULES:
            raise ValueError(f"genotype: more than {MAX_MODULES} modules")
        if not isinstance(node, Node) or node.type not in (("core",) if root else ("brick", "hinge")):
            kind = node.type if isinstance(node, Node) else type(node).__name__
            raise ValueError(f"genotype: {where} is a {kind!r}, not {'the core' if root else 'a brick or hinge'}")
        allowed = HINGE_ROTATIONS if node.type == "hinge" else (0.0,)
        if not _number(node.rotation) or node.rotation not in allowed:
            raise ValueError(f"genotype: {where}'s rotation {node.rotation!r} is not "
                             f"{' or '.join(f'{r!r}' for r in allowed)}")
        if node.type == "hinge":
            gene, params = node.gene, node.params
            if isinstance(gene, bool) or not isinstance(gene, int) or not 0 <= gene < next_gene:
                raise ValueError(f"genotype: {where}'s gene {gene!r} is not an integer in 0..next_gene-1")
            if gene in genes:
                raise ValueError(f"genotype: {where}'s gene {gene} is used twice")
            genes.add(gene)
            if (not isinstance(params, tuple) or len(params) != N_PARAMS
                    or not all(_number(p) and 0.0 <= p <= 1.0 for p in params)):
                raise ValueError(f"genotype: {where}'s params {params!r} are not {N_PARAMS} numbers in [0, 1]")
        elif node.gene is not None or node.params is not None:
            raise ValueError(f"genotype: {where} is a {node.type} with a gene or params")
        options = slots(node.type, central)
        slot_names = [slot for slot, _ in node.children] if isinstance(node.children, tuple) else None
        if slot_names is None or any(not isinstance(c, tuple) or len(c) != 2 for c in node.children):
            raise ValueError(f"genotype: {where}'s children are not (slot, node) pairs")
        for slot in slot_names:
            if slot not in options:
                raise ValueError(f"genotype: {where} (a {node.type}) has no slot {slot!r}: "
                                 f"{', '.join(options)}")
        if len(set(slot_names)) < len(slot_names) or slot_names != sorted(slot_names, key=SLOT_ORDER.index):
            raise ValueError(f"genotype: {where}'s slots {slot_names} are repeated or not in SLOT_ORDER")
        stack += [(child, central and slot != PAIR, f"{where}/{slot}", False) for slot, child in node.children]


def check_tree(tree) -> None:
    """ValueError (naming the node, e.g. body/right/left) unless `tree` is a body tree simulation.py can
    build faithfully (penguin.json vocabulary): a core root, bricks and hinges below it on faces their
    parent has (FACES), rotations (required below the core) multiples of π/2, at most MAX_MODULES
    modules (so depth below MAX_MODULES) in distinct grid cells. Other keys are ignored."""
    _check_node_dicts(tree, None, "body tree")
    stack = [(tree, "body", True)]
    while stack:
        node, where, root = stack.pop()
        if node.get("type") not in (("core",) if root else ("brick", "hinge")):
            raise ValueError(f"body tree: {where} is a {node.get('type')!r}, not "
                             f"{'a core' if root else 'a brick or hinge'}")
        if not root and "rotation" not in node:
            raise ValueError(f"body tree: {where} has no rotation")
        rotation = node.get("rotation", 0.0)
        turns = rotation / (math.pi / 2) if _number(rotation) else math.nan
        if not (math.isfinite(turns) and abs(turns - round(turns)) <= ROTATION_TOLERANCE):
            raise ValueError(f"body tree: {where}'s rotation {rotation!r} is not a multiple of π/2")
        for face in node.get("children", {}):
            if face not in FACES[node["type"]]:
                raise ValueError(f"body tree: {where} (a {node['type']}) has no face {face!r}: "
                                 f"{', '.join(FACES[node['type']])}")
        stack += [(child, f"{where}/{face}", False) for face, child in node.get("children", {}).items()]
    cells = [cell for _, cell, _ in module_poses(tree)]
    if len(set(cells)) < len(cells):
        twice = next(cell for cell in cells if cells.count(cell) > 1)
        raise ValueError(f"body tree: two modules in grid cell {twice}")


### Tree edit distance (SPEC §11): Zhang & Shasha (1989), unit costs, label = module type.
# Ordered trees, children in SLOT_ORDER; a mirrored pair is one genotype node; phase flag ignored.


def _postorder(root: Node) -> tuple[list[str], list[int]]:
    """Labels and leftmost-leaf indices l(i) of the nodes in post-order, 1-based (index 0 unused)."""
    labels, leftmost = [None], [None]

    def visit(node):
        first = None
        for _, child in node.children:
            leaf = visit(child)
            first = leaf if first is None else first
        labels.append(node.type)
        leftmost.append(first if first is not None else len(labels) - 1)
        return leftmost[-1]

    visit(root)
    return labels, leftmost


def tree_edit_distance(a: Genotype, b: Genotype) -> int:
    """Minimum number of node insertions, deletions and relabellings turning a's tree into b's."""
    label_a, l_a = _postorder(a.body)
    label_b, l_b = _postorder(b.body)
    n, m = len(label_a) - 1, len(label_b) - 1
    # keyroots: the root and every node with a left sibling = highest node for each l value
    keyroots_a = sorted({l_a[i]: i for i in range(1, n + 1)}.values())
    keyroots_b = sorted({l_b[j]: j for j in range(1, m + 1)}.values())
    treedist = np.zeros((n + 1, m + 1), dtype=int)
    for i in keyroots_a:
        for j in keyroots_b:
            # forestdist over the forests l(i)..x and l(j)..y; row/column 0 = empty forest
            di, dj = l_a[i] - 1, l_b[j] - 1
            fd = np.zeros((i - di + 1, j - dj + 1), dtype=int)
            fd[:, 0] = np.arange(i - di + 1)
            fd[0, :] = np.arange(j - dj + 1)
            for x in range(l_a[i], i + 1):
                for y in range(l_b[j], j + 1):
                    delete, insert = fd[x - di - 1, y - dj] + 1, fd[x - di, y - dj - 1] + 1
                    if l_a[x] == l_a[i] and l_b[y] == l_b[j]:  # both forests are whole trees
                        relabel = fd[x - di - 1, y - dj - 1] + (label_a[x] != label_b[y])
                        fd[x - di, y - dj] = treedist[x, y] = min(delete, insert, relabel)
                    else:
                        subtrees = fd[l_a[x] - 1 - di, l_b[y] - 1 - dj] + treedist[x, y]
                        fd[x - di, y - dj] = min(delete, insert, subtrees)
    return int(treedist[n, m])


### Top-down distance (SPEC §11): the authors' measure for the parent-distance figure.
# Selkow's (1977) top-down edit distance: an edit mapping that maps a node only if it maps its
# parent, so a deleted node takes its subtree with it. Same trees as tree_edit_distance (label =
# module type, children in SLOT_ORDER, a mirrored pair is one node); it is never below it.


def _n_nodes(node: Node) -> int:
    return 1 + sum(_n_nodes(child) for _, child in node.children)


def _top_down(x: Node, y: Node) -> int:
    """Relabel cost of the roots plus the cheapest alignment of their ordered child lists."""
    xs, ys = [c for _, c in x.children], [c for _, c in y.children]
    size_x, size_y = [_n_nodes(c) for c in xs], [_n_nodes(c) for c in ys]
    # D[i][j]: cost of aligning the first i children of x with the first j children of y
    D = [[0] * (len(ys) + 1) for _ in range(len(xs) + 1)]
    for i in range(1, len(xs) + 1):
        D[i][0] = D[i - 1][0] + size_x[i - 1]
    for j in range(1, len(ys) + 1):
        D[0][j] = D[0][j - 1] + size_y[j - 1]
    for i in range(1, len(xs) + 1):
        for j in range(1, len(ys) + 1):
            D[i][j] = min(D[i - 1][j] + size_x[i - 1],  # delete x's child subtree
                          D[i][j - 1] + size_y[j - 1],  # insert y's child subtree
                          D[i - 1][j - 1] + _top_down(xs[i - 1], ys[j - 1]))  # match the two children
    return int(x.type != y.type) + D[len(xs)][len(ys)]


def top_down_distance(a: Genotype, b: Genotype) -> int:
    """Roots compared (relabel cost 1), ordered child lists aligned by a sequence dynamic programme:
    delete a child subtree (cost = its node count), insert one (its node count) or match two
    children (their distance, recursively)."""
    return _top_down(a.body, b.body)


### Mutation sizes: how many modules one body mutation changes


MUTATION_SIZE_BINS = 7  # offspring with 0, 1, …, 5 and 6 or more modules changed


def mutation_kind(parent: Genotype, child: Genotype) -> str:
    """The body mutation that made `child`: an add always grows the genotype, a remove always
    shrinks it, a phase switch keeps its size."""
    change = genotype_size(child) - genotype_size(parent)
    return "add" if change > 0 else "remove" if change < 0 else "phase"


def modules_changed(parent: Genotype, child: Genotype) -> int:
    """Modules the body mutation put into or took out of the genotype: |genotype_size(child) −
    genotype_size(parent)|, mirrored copies counted twice (an add only adds, a remove only deletes)."""
    return abs(genotype_size(child) - genotype_size(parent))


def mutation_size_table(pairs) -> dict[str, tuple[int, ...]]:
    """Per body-mutation kind, the number of (parent, child) pairs with 0, 1, …, 5 and 6 or more
    modules changed (MUTATION_SIZE_BINS columns)."""
    table = {}
    for parent, child in pairs:
        row = table.setdefault(mutation_kind(parent, child), [0] * MUTATION_SIZE_BINS)
        row[min(modules_changed(parent, child), MUTATION_SIZE_BINS - 1)] += 1
    return {kind: tuple(row) for kind, row in sorted(table.items())}


def drifting_pool(rng: np.random.Generator, controller: str, pool_size: int,
                  generations: int) -> list[tuple[Genotype, Genotype]]:
    """(parent, child) pairs of a pool of random genotypes evolving without selection: every
    generation each member is replaced by its offspring. Input for mutation_size_table."""
    pool, pairs = [random_genotype(rng) for _ in range(pool_size)], []
    for _ in range(generations):
        children = [mutate(parent, rng, controller) for parent in pool]
        pairs += zip(pool, children)
        pool = children
    return pairs
