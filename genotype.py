"""Body genotype: a direct tree encoding with mirrored pairs (SPEC §5), its mutations as the
authors' code makes them, its development into the body tree that simulation.py builds (SPEC §1-2)
as the authors' BodyDeveloper develops it, the authors' serialized form, and the tree edit distance
and the authors' top-down distance between genotypes (SPEC §11).

Start reading at `mutate`, an offspring's genotype (its controller mutated, then one body mutation:
`body_mutation`), and `random_genotype`, an initial body; then `develop`: the authors' developer,
breadth-first, each copy of a mirrored pair placed on its own on the physical face their direction
tables give (`correct_direction`), on Revolve2's integer grid (`attach`), in the body-tree
vocabulary of data/penguin.json (the core's frame is Revolve2's; the authors' core key `right` is on
its physical right face, the direction of travel). `from_authors` and `to_authors` read and write
the authors' serialized genotypes. The distances follow; JSON and validation, at the end, are not
the method: `check_genotype` and `check_tree` refuse bodies no operator makes (from_json and
from_authors check every genotype they read).

    rng = np.random.default_rng(1)
    parent = random_genotype(rng)
    child, kind = mutate(parent, rng, "sine")  # the body mutations depend on the controller
    body = develop(child)            # body.tree -> simulation.compile_robot, body.hinges -> controllers
    tree_edit_distance(parent, child)

Every node stores `central`, set when it is created (on the mirror plane, i.e. not below a mirrored
pair) and never updated: it decides the node's slots and how development reads them. A remove can
move a node to the other side without changing it (SPEC §5), as in the authors' code. A node's
children are kept in insertion order (a new or re-attached child goes at the end), and every walk
over them (development, pre-order numbering, the distances, JSON) uses that order.

Gene identities: every genotype hinge carries `gene`, an int that never changes once drawn.
A genotype also carries `next_gene`, a counter that only grows along a lineage: a new hinge
takes `next_gene` and increments it; offspring inherit the counter. A removed id is therefore
never handed out again in the lineage, so an id present in both parent and child is the same
hinge, and a child's new hinge has an id the parent never had.
"""
import json
import math
import uuid
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from controllers import N_PARAMS  # controller parameters per genotype hinge


### Numbers of SPEC §5

MAX_MODULES = 21  # modules development places, core included (authors' code; the paper says 20)
MAX_GENOTYPE_SIZE = 21  # an add is kept only if the module count is at most this (authors: < 20 × 1.1)
INITIAL_SIZE = (15, 19)  # random initial body: N₀ uniform in 15..19 (authors: rng.integers(15, 20)), adds until ≥ N₀
P_BRICK = 0.7  # random-walk add: brick with p = 0.7, else hinge
P_ALTERNATING = 0.5  # random initial body: the phase flag is set with p = 0.5
HINGE_ROTATIONS = (0.0, math.pi / 2)  # rad; 0: the child pitches up and down, π/2: it swings sideways
SINE_BODY_MUTATION_P = {"add": 0.45, "remove": 0.45, "phase": 0.10}
CPG_BODY_MUTATION_P = {"add": 0.5, "remove": 0.5}  # the phase flag has no effect on a CPG: no clones
BODY_MUTATION_P = {"sine": SINE_BODY_MUTATION_P, "cpg": CPG_BODY_MUTATION_P}  # by controller
MAX_EDITS = 2  # add / remove: k ∈ {1, 2} (authors' MAX_ADD_MODULES = MAX_DELETE_MODULES = 2; paper: "up to 3")
PARAM_SIGMA = 0.1  # controller mutation: Gaussian noise on every parameter, clipped to [0, 1]


### Genotype slots

PAIR = "sides"  # the mirrored-pair slot: its node is built once per direction of its authors' key
CORE_SLOTS = ("front", "back", PAIR)
CENTRAL_BRICK_SLOTS = ("front", "up", "down", PAIR)
BRICK_SLOTS = ("front", "left", "right", "up", "down")  # brick off the mirror plane
HINGE_SLOTS = ("attachment",)
# The authors' keys of our slots (SPEC §5), for development, the remove's re-attachment rules and
# their serialized form: their core's (right) is our front (the physical right face, the direction
# of travel), its (left) our back, its pair (front, back) our sides; a central brick's pair
# (left, right) is our sides; other slots have the same name.
CORE_KEYS = {"front": "right", "back": "left", PAIR: "front,back"}
CENTRAL_BRICK_KEYS = {"front": "front", "up": "up", "down": "down", PAIR: "left,right"}


@dataclass(frozen=True)
class Node:
    """One genotype module. Children are (slot, node) pairs in insertion order."""

    type: str  # "core" | "brick" | "hinge"
    rotation: float = 0.0  # rad; hinges 0 or π/2, bricks and core 0
    gene: int | None = None  # hinges: stable identity of the controller parameters
    params: tuple[float, ...] | None = None  # hinges: N_PARAMS values in [0, 1]
    children: tuple[tuple[str, "Node"], ...] = ()
    central: bool = True  # created on the mirror plane (the core: True); never updated

    def child(self, slot: str) -> "Node | None":
        return dict(self.children).get(slot)


@dataclass(frozen=True)
class Genotype:
    body: Node  # type "core"
    alternating: bool  # the core's phase flag: True = mirrored copies get phase offset π (sine only)
    next_gene: int  # identity of the next new hinge; only grows along a lineage


def slots(node_type: str, central: bool) -> tuple[str, ...]:
    """Genotype slots of a node of this type and `central` flag."""
    if node_type == "core":
        return CORE_SLOTS
    if node_type == "hinge":
        return HINGE_SLOTS
    return CENTRAL_BRICK_SLOTS if central else BRICK_SLOTS


def authors_keys(node: Node) -> dict[str, str]:
    """Our slot -> the authors' key, for the node's type and flag (SPEC §5's table)."""
    if node.type == "core":
        return CORE_KEYS
    if node.type == "brick" and node.central:
        return CENTRAL_BRICK_KEYS
    return {slot: slot for slot in slots(node.type, node.central)}


def walk(node: Node, copies: int = 1, path: tuple[str, ...] = ()):
    """Yield (path, node, copies) for every node in depth-first pre-order, children in insertion order;
    `copies` = the modules the node stands for, doubled by every mirrored pair slot on its path."""
    yield path, node, copies
    for slot, child in node.children:
        yield from walk(child, copies * (2 if slot == PAIR else 1), path + (slot,))


def _subtree(node: Node, path: tuple[str, ...]) -> Node:
    for slot in path:
        node = node.child(slot)
    return node


def _replace(node: Node, path: tuple[str, ...], subtree: Node | None) -> Node:
    """Copy of `node` with the subtree at `path` replaced (None: removed); a child in a new slot goes at
    the end of its parent's children, a replaced one keeps its place."""
    if not path:
        return subtree
    slot, rest = path[0], path[1:]
    children = dict(node.children)
    new_child = _replace(children[slot], rest, subtree) if rest else subtree
    if new_child is None:
        children.pop(slot, None)
    else:
        children[slot] = new_child
    return replace(node, children=tuple(children.items()))


def genotype_size(genotype: Genotype) -> int:
    """The module count of every size rule (SPEC §5): the core 1, every other node 1, doubled by each
    mirrored pair slot on its path (by where the node is, whatever its flag)."""
    return sum(copies for _, _, copies in walk(genotype.body))


def params_of(genotype: Genotype) -> dict[int, tuple[float, ...]]:
    """The genotype's own controller parameters, keyed by gene identity."""
    return {node.gene: node.params for _, node, _ in walk(genotype.body) if node.type == "hinge"}


def gene_ids(genotype: Genotype) -> tuple[int, ...]:
    """Sorted identities of the genotype's hinges: the order of the BO search space."""
    return tuple(sorted(params_of(genotype)))


def search_dimension(genotype: Genotype) -> int:
    """D = N_PARAMS × the genotype's hinges: the dimension of its controller's BO search space (SPEC §7)."""
    return N_PARAMS * len(gene_ids(genotype))


def params_vector(genotype: Genotype) -> np.ndarray:
    """The genotype's controller parameters in gene_ids order, shape (N_PARAMS * H,)."""
    params = params_of(genotype)
    return np.array([params[gene] for gene in gene_ids(genotype)], dtype=float).reshape(-1)


### Variation (SPEC §5): random-walk add, remove, phase switch, controller mutation


def random_walk_add(genotype: Genotype, rng: np.random.Generator) -> Genotype:
    """Walk down from the core through uniformly drawn slots until one is empty; put a new
    brick (P_BRICK) or hinge (random rotation, fresh gene, uniform parameters) there, at the end of
    its parent's children, central iff its parent is central and the slot is a single slot."""
    node, path = genotype.body, ()
    while True:
        options = slots(node.type, node.central)
        slot = options[rng.integers(len(options))]
        child = node.child(slot)
        if child is None:
            break
        node, path = child, path + (slot,)
    central = node.central and slot != PAIR
    if rng.random() < P_BRICK:
        leaf, next_gene = Node("brick", central=central), genotype.next_gene
    else:
        rotation = HINGE_ROTATIONS[rng.integers(len(HINGE_ROTATIONS))]
        params = tuple(float(value) for value in rng.random(N_PARAMS))
        leaf = Node("hinge", rotation, gene=genotype.next_gene, params=params, central=central)
        next_gene = genotype.next_gene + 1
    return replace(genotype, body=_replace(genotype.body, path + (slot,), leaf), next_gene=next_gene)


def remove_node(genotype: Genotype, path: tuple[str, ...]) -> Genotype:
    """Detach the node R at `path` from its slot s on its parent P and re-attach R's children C (in
    R's order, C in R's slot c) to P by the authors' rules, in the authors' keys (SPEC §5):
    (i) P a hinge and c = front -> P's attachment; (ii) else P the core or a brick and c = attachment
    (R a hinge) -> s; (iii) else P the core and c ∈ {front, back} -> the core's pair; (iv) otherwise
    the key c itself. C goes to the end of P's children if that key is a slot of P (for P's type and
    flag) and is free; otherwise it is dropped with its subtree. No side check; flags are kept, so a
    node can land on the other side of the mirror plane. The parameters of the hinges that leave the
    tree leave with them."""
    parent_path, s = path[:-1], path[-1]
    parent = _subtree(genotype.body, parent_path)
    removed = parent.child(s)
    parent_keys, removed_keys = authors_keys(parent), authors_keys(removed)
    slot_of = {key: slot for slot, key in parent_keys.items()}  # the authors' key -> P's slot
    children = {slot: child for slot, child in parent.children if slot != s}
    for c_slot, child in removed.children:
        c = removed_keys[c_slot]
        if parent.type == "hinge" and c == "front":  # (i)
            key = "attachment"
        elif parent.type in ("core", "brick") and c == "attachment":  # (ii)
            key = parent_keys[s]
        elif parent.type == "core" and c in ("front", "back"):  # (iii)
            key = parent_keys[PAIR]
        else:  # (iv)
            key = c
        target = slot_of.get(key)
        if target is not None and target not in children:
            children[target] = child
    new_parent = replace(parent, children=tuple(children.items()))
    return replace(genotype, body=_replace(genotype.body, parent_path, new_parent))


def body_mutation(genotype: Genotype, rng: np.random.Generator, controller: str) -> tuple[Genotype, str]:
    """One body mutation as the authors' mutate_body_start makes it, and its kind: draw r ~ U[0, 1) and
    the kind from the controller's BODY_MUTATION_P (add, remove, then phase); add = k ∈ {1, …, MAX_EDITS}
    random-walk adds, kept only if the module count is at most MAX_GENOTYPE_SIZE (else start again from
    `genotype` with a fresh r); remove = k times a node uniform among the non-core nodes in pre-order
    (stop early at a bare core), always kept (a bare core's remove changes nothing); phase = toggle the
    flag."""
    p = BODY_MUTATION_P[controller]
    while True:
        r = rng.random()
        if r > p["add"] + p["remove"]:  # remove up to r = 0.9 inclusive, as the authors' `<= 0.9`
            return replace(genotype, alternating=not genotype.alternating), "phase"
        kind, offspring = "add" if r < p["add"] else "remove", genotype
        for _ in range(int(rng.integers(1, MAX_EDITS + 1))):
            if kind == "add":
                offspring = random_walk_add(offspring, rng)
                continue
            paths = [path for path, _, _ in walk(offspring.body) if path]  # every node but the core, pre-order
            if not paths:
                break
            offspring = remove_node(offspring, paths[rng.integers(len(paths))])
        if kind == "remove" or genotype_size(offspring) <= MAX_GENOTYPE_SIZE:
            return offspring, kind


def _mutate_params(node: Node, rng: np.random.Generator) -> Node:
    """Gaussian noise (σ = PARAM_SIGMA) on every hinge parameter, clipped to [0, 1]; pre-order."""
    params = node.params
    if node.type == "hinge":
        noisy = np.clip(np.array(params) + rng.normal(0.0, PARAM_SIGMA, N_PARAMS), 0.0, 1.0)
        params = tuple(float(value) for value in noisy)
    children = tuple((slot, _mutate_params(child, rng)) for slot, child in node.children)
    return replace(node, params=params, children=children)


def mutate(parent: Genotype, rng: np.random.Generator, controller: str) -> tuple[Genotype, str]:
    """The offspring of `parent` (SPEC §5): its controller mutated (PARAM_SIGMA), then exactly one body mutation
    drawn for `controller` ("sine" or "cpg"); and that body mutation's kind: "add", "remove" or "phase"."""
    return body_mutation(replace(parent, body=_mutate_params(parent.body, rng)), rng, controller)


def random_genotype(rng: np.random.Generator) -> Genotype:
    """Random initial body as the authors' initialize_body: N₀ uniform in INITIAL_SIZE, then random-walk
    adds from a bare core until the module count is at least N₀ (so 15..20: a mirrored add counts 2).
    No add is rejected, so collisions make developed bodies smaller than the genotype."""
    n_0 = int(rng.integers(INITIAL_SIZE[0], INITIAL_SIZE[1] + 1))
    genotype = Genotype(Node("core"), alternating=bool(rng.random() < P_ALTERNATING), next_gene=0)
    while genotype_size(genotype) < n_0:
        genotype = random_walk_add(genotype, rng)
    return genotype


### Frames on the integer grid (SPEC §1-2)
# A module's frame is a 3x3 integer rotation matrix whose columns are its local axes in the core
# frame; local +x points away from the parent. FACE_FRAMES[face] is the frame of a face in its
# module's frame (outward axis = its +x); a child's frame is the face frame rolled about that axis
# by the child's rotation. Checked against Revolve2's compiled penguin in the tests.


COS_SIN = ((1, 0), (0, 1), (-1, 0), (0, -1))  # (cos, sin) of k quarter turns, k = 0..3


def quarter_turns(rotation: float) -> int:
    """A rotation in radians as a number of quarter turns, 0..3; ValueError unless it is a multiple of π/2
    (within ROTATION_TOLERANCE, for rotations written rounded)."""
    turns = rotation / (math.pi / 2)
    if not (math.isfinite(turns) and abs(turns - round(turns)) <= ROTATION_TOLERANCE):
        raise ValueError(f"rotation {rotation!r} is not a multiple of π/2")
    return round(turns) % 4


def _rz(quarter_turns: int) -> np.ndarray:
    c, s = COS_SIN[quarter_turns % 4]
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ry(quarter_turns: int) -> np.ndarray:
    c, s = COS_SIN[quarter_turns % 4]
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _roll(rotation: float) -> np.ndarray:
    """Rotation about local +x by `rotation` rad (a multiple of π/2)."""
    c, s = COS_SIN[quarter_turns(rotation)]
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


MIRROR = np.diag([-1, 1, 1])  # x -> -x: the plane of the core's pair (the authors' front,back), where
# a mirrored copy goes; their developer makes many bodies mirror images across it, not all (SPEC §5)


def child_frame(frame: np.ndarray, face: str, rotation: float) -> np.ndarray:
    """Frame of a child attached at `face` of a module with `frame`, rolled by `rotation`."""
    return frame @ FACE_FRAMES[face] @ _roll(rotation)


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


### Development (SPEC §5): the authors' BodyDeveloper (body_genotype_direct.py, branch alife2025)
# Their tables, by their names: a face name (their key's direction) -> the physical face it is put on.
NOT_STRAIGHT_DIRECTION = {"left": "up", "up": "left", "right": "down", "down": "right"}  # a central parent, not straight
TO_MAKE_IT_EVEN_MORE_COMPLICATED = {"up": "down", "down": "up"}  # a mirrored parent, not straight
REVERSE_DIRECTION = {"left": "right", "right": "left"}  # a mirrored parent, straight


@dataclass(frozen=True)
class Hinge:
    """One physical hinge: its genotype hinge, whether it is a mirrored copy, its grid cell."""

    gene: int
    mirrored: bool  # built with module_mirror: the sine's phase offset π falls on it when `alternating`
    cell: tuple[int, int, int]


@dataclass(frozen=True)
class Body:
    tree: dict  # penguin.json vocabulary, plus "gene" on every hinge node
    hinges: tuple[Hinge, ...]  # depth-first pre-order of `tree`: simulation.py's actuator order
    n_modules: int  # placed modules, core included


@dataclass(frozen=True)
class _Placed:
    """One placed module: its body-tree node, frame (3, 3) and grid cell."""

    node: dict
    frame: np.ndarray
    cell: tuple[int, int, int]


def tree_body(tree: dict) -> Body:
    """A Body for a bare tree: hinges in pre-order with their grid cells; none counts as a mirrored copy."""
    poses = module_poses(tree)
    hinges = tuple(Hinge(gene=i, mirrored=False, cell=cell)
                   for i, (_, cell, _) in enumerate(p for p in poses if p[0]["type"] == "hinge"))
    return Body(tree, hinges, len(poses))


def reverse_rotation(rotation: float) -> float:
    """A mirrored copy's rotation (the authors' reverse_rotation): π/2 <-> 3π/2, 0 and π kept."""
    return (-quarter_turns(rotation) % 4) * (math.pi / 2)


def attach(parent: _Placed, face: str, rotation: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Frame and grid cell of a child put on `face` of a placed module, rolled by `rotation`: the
    cell Revolve2's Body.grid_position gives it (exact, on integer frames)."""
    frame = child_frame(parent.frame, face, rotation)
    return frame, tuple(int(v) for v in np.add(parent.cell, frame[:, 0]))


def correct_direction(parent: Node, direction: str, mirror: bool, straight: bool) -> str:
    """The physical face the authors put a child on, from its key's `direction` and the parent's
    flags: a central parent that is not straight swaps left/right with up/down (a rolled spine);
    else a mirrored parent swaps up/down when not straight, left/right when straight."""
    if parent.central and not straight:
        return NOT_STRAIGHT_DIRECTION.get(direction, direction)
    if mirror and not straight:
        return TO_MAKE_IT_EVEN_MORE_COMPLICATED.get(direction, direction)
    if mirror:
        return REVERSE_DIRECTION.get(direction, direction)
    return direction


def develop(genotype: Genotype) -> Body:
    """The authors' BodyDeveloper.develop. A queue of (node, placed module, module_mirror, straight),
    the core first (False, True); for each popped node, its children in insertion order, and for each
    child every direction of its authors' key ("front,back": front, then back): the child's copy is
    put on the face correct_direction gives, with its rotation reversed if direction_mirror; it is
    kept unless its cell is taken or 21 cells are (their `len(grid) > 20`, tested before appending),
    and only a kept copy toggles direction_mirror, so when a pair's first copy fails the second is
    built unmirrored. A kept copy is queued with direction_mirror and straight, flipped if the child
    is a central node with rotation ≠ 0 (a rolled spine hinge) and again if its key is the core's
    down (never: the core has no down slot). Each module's children stay in the order they were put,
    as in Revolve2's child dict, so the tree's pre-order of hinges is Revolve2's."""
    root = {"type": "core", "rotation": 0.0}
    grid = {(0, 0, 0)}
    hinge_of = {}  # id(body-tree node) -> Hinge
    queue = deque([(genotype.body, _Placed(root, np.eye(3, dtype=int), (0, 0, 0)), False, True)])
    while queue:
        node, parent, mirror, straight = queue.popleft()
        keys = authors_keys(node)
        for slot, child in node.children:
            direction_mirror = mirror
            for direction in keys[slot].split(","):
                face = correct_direction(node, direction, mirror, straight)
                rotation = reverse_rotation(child.rotation) if direction_mirror else child.rotation
                frame, cell = attach(parent, face, rotation)
                if cell in grid or len(grid) >= MAX_MODULES:
                    continue  # first-face-fails: direction_mirror is not toggled
                grid.add(cell)
                tree_node = {"type": child.type, "rotation": rotation}
                if child.type == "hinge":
                    tree_node["gene"] = child.gene
                    hinge_of[id(tree_node)] = Hinge(child.gene, direction_mirror, cell)
                parent.node.setdefault("children", {})[face] = tree_node
                child_straight = straight if child.rotation == 0.0 or not child.central else not straight
                if node.type == "core" and direction == "down":
                    child_straight = not child_straight
                queue.append((child, _Placed(tree_node, frame, cell), direction_mirror, child_straight))
                direction_mirror = not direction_mirror
    hinges = tuple(hinge_of[id(n)] for n, _, _ in module_poses(root) if n["type"] == "hinge")
    return Body(root, hinges, len(grid))


### Tree edit distance (SPEC §11): Zhang & Shasha (1989), unit costs, label = module type.
# Ordered trees, children in insertion order; a mirrored pair is one genotype node; flags and phase ignored.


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
# module type, children in insertion order, a mirrored pair is one node); it is never below it.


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


### JSON (exact round trip: Python's float repr is exact); not the method from here on


def _node_to_dict(node: Node) -> dict:
    data = {"type": node.type, "rotation": node.rotation, "central": node.central}
    if node.type == "hinge":
        data["gene"] = node.gene
        data["params"] = list(node.params)
    if node.children:
        data["children"] = {slot: _node_to_dict(child) for slot, child in node.children}
    return data


def _node_from_dict(data: dict, parent_central: bool | None = None, slot: str | None = None) -> Node:
    """A node and its subtree, children in the JSON's order. A node without "central" (genotypes stored
    before RULES_VERSION 3, whose removes never moved a node across the mirror plane) gets the flag it
    was created with: the core True, any other node iff its parent is central and `slot` is not PAIR."""
    central = data.get("central", True if parent_central is None else parent_central is True and slot != PAIR)
    children = tuple((s, _node_from_dict(child, central, s)) for s, child in data.get("children", {}).items())
    params = tuple(data["params"]) if "params" in data else None
    return Node(data["type"], data["rotation"], data.get("gene"), params, children, central)


def to_json(genotype: Genotype) -> str:
    return json.dumps({"alternating": genotype.alternating, "next_gene": genotype.next_gene,
                       "body": _node_to_dict(genotype.body)})


def from_json(text: str) -> Genotype:
    """The genotype of a `to_json` text, checked by `check_genotype`: ValueError naming what is wrong (bad
    JSON, NaN or Infinity, more than MAX_GENOTYPE_SIZE nodes, an invalid body)."""
    data = parse_json(text, "genotype")
    if not isinstance(data, dict) or not {"alternating", "next_gene", "body"} <= data.keys():
        raise ValueError("genotype: not a JSON object with alternating, next_gene and body")
    _check_node_dicts(data["body"], NODE_KEYS, "genotype", MAX_GENOTYPE_SIZE, "nodes")
    genotype = Genotype(_node_from_dict(data["body"]), data["alternating"], data["next_gene"])
    check_genotype(genotype)
    return genotype


### The authors' serialized genotypes (their CoreGenotype.serialize(), as their database stores it)

AUTHORS_NODE_KEYS = ("type", "rotation", "central", "children", "brain_index", "reverse_phase")
AUTHORS_PHASE_CODES = {0: False, 1: True}  # the core's reverse_phase: 0 -> 0, 1 -> π (2, 3 are never drawn)
DEFAULT_PARAMS = (0.5,) * N_PARAMS  # a hinge's controller parameters when none are given: mid-range
# (the serialized body carries none: the authors keep them in the brain genotype)


def _flag(value, where: str) -> bool:
    if value not in (0, 1) or isinstance(value, float):
        raise ValueError(f"authors' genotype: {where}'s central flag {value!r} is not 0 or 1")
    return bool(value)


def _gene(value, where: str) -> int:
    try:
        return uuid.UUID(value).int
    except (TypeError, ValueError, AttributeError):
        raise ValueError(f"authors' genotype: {where}'s brain_index {value!r} is not a UUID") from None


def _node_from_authors(data: dict, where: str, params: dict) -> Node:
    """Our node of an authors' node: their keys through the inverse of authors_keys, in their order."""
    central = _flag(data.get("central", 0), where)
    kind = data["type"]
    if kind not in ("core", "brick", "hinge"):
        raise ValueError(f"authors' genotype: {where} is a {kind!r}, not a core, brick or hinge")
    slot_of = {key: slot for slot, key in authors_keys(Node(kind, central=central)).items()}
    children = []
    for key, child in data["children"].items():
        if key not in slot_of:
            raise ValueError(f"authors' genotype: {where} (a{' central' if central else 'n off-plane'} {kind}) "
                             f"has no key {key!r}: {', '.join(slot_of)}")
        children.append((slot_of[key], _node_from_authors(child, f"{where}/{key}", params)))
    gene = _gene(data.get("brain_index"), where) if kind == "hinge" else None
    node_params = tuple(params.get(gene, DEFAULT_PARAMS)) if kind == "hinge" else None
    return Node(kind, data["rotation"], gene, node_params, tuple(children), central)


def from_authors(serialized: dict, controller: str, params: dict | None = None) -> Genotype:
    """Our genotype of an authors' serialized one: slots by the inverse of authors_keys (children in
    their order), central flags, gene = the hinge's brain_index UUID as an integer, alternating = the
    core's reverse_phase code (1 = π), next_gene one above the largest gene. Hinge parameters from
    `params` (gene -> N_PARAMS values), else DEFAULT_PARAMS. `controller` ("sine" or "cpg") is checked
    only: the genotype is the same under both (the phase flag is inert under the CPG). ValueError
    naming what is wrong, then check_genotype's checks."""
    if controller not in BODY_MUTATION_P:
        raise ValueError(f"authors' genotype: controller {controller!r} is not {' or '.join(BODY_MUTATION_P)}")
    _check_node_dicts(serialized, AUTHORS_NODE_KEYS, "authors' genotype", MAX_GENOTYPE_SIZE, "nodes")
    code = serialized.get("reverse_phase")
    if code not in AUTHORS_PHASE_CODES or isinstance(code, (bool, float)):
        raise ValueError(f"authors' genotype: the core's reverse_phase {code!r} is not 0 or 1")
    body = _node_from_authors(serialized, "body", params or {})
    genes = [node.gene for _, node, _ in walk(body) if node.type == "hinge"]
    genotype = Genotype(body, AUTHORS_PHASE_CODES[code], max(genes, default=-1) + 1)
    check_genotype(genotype)
    return genotype


def authors_brain(serialized: str) -> dict[int, tuple[float, ...]]:
    """The authors' serialized brain (their database's `serialized_brain`: "UUID:a,p,o;UUID:a,p,o;...") as
    from_authors' `params`: gene -> its N_PARAMS values. ValueError naming a malformed entry."""
    params = {}
    for entry in serialized.split(";"):
        key, _, values = entry.partition(":")
        try:
            gene, numbers = uuid.UUID(key.strip()).int, tuple(float(v) for v in values.split(","))
        except ValueError:
            raise ValueError(f"authors' brain: {entry[:60]!r} is not UUID:a,p,o") from None
        if len(numbers) != N_PARAMS or not valid_params(numbers):
            raise ValueError(f"authors' brain: {entry[:60]!r} needs {N_PARAMS} values in [0, 1]")
        params[gene] = numbers
    return params


def _node_to_authors(node: Node) -> dict:
    data = {"type": node.type, "rotation": node.rotation, "central": int(node.central), "children": {}}
    keys = authors_keys(node)
    for slot, child in node.children:
        data["children"][keys[slot]] = _node_to_authors(child)
    if node.type == "hinge":
        data["brain_index"] = str(uuid.UUID(int=node.gene))
    return data


def to_authors(genotype: Genotype) -> dict:
    """The authors' serialized form of `genotype` (from_authors' inverse, without the parameters)."""
    data = _node_to_authors(genotype.body)
    data["reverse_phase"] = int(genotype.alternating)
    return data


### Validation: genotypes and body trees from files (SPEC §1, §5)

NODE_KEYS = ("type", "rotation", "central", "gene", "params", "children")  # a genotype node's JSON keys (_node_to_dict)
ROTATION_TOLERANCE = 1e-6  # quarter turns (≈ 1.6e-6 rad): a body tree's rotation may be written rounded
# (penguin.json: 1.570796327)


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


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def valid_params(params) -> bool:
    """Whether `params` (a tuple or list) are one hinge's N_PARAMS finite numbers in [0, 1]."""
    return (isinstance(params, (tuple, list)) and len(params) == N_PARAMS
            and all(_finite_number(p) and 0.0 <= p <= 1.0 for p in params))


def _check_node_dicts(root, keys: tuple[str, ...] | None, what: str, limit: int, unit: str) -> None:
    """Iteratively (no recursion on untrusted depth): every node a dict (with only `keys`, type and rotation
    among them, if given) whose "children" is a dict of nodes, at most `limit` nodes in all (so depth
    below `limit`)."""
    stack, count = [(root, "body")], 0
    while stack:
        node, where = stack.pop()
        count += 1
        if count > limit:
            raise ValueError(f"{what}: more than {limit} {unit}")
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


MAY_HOLD = {  # module type: (its place, its rotations, whether it has a gene and parameters) (SPEC §1)
    "core": ("root", (0.0,), False),
    "brick": ("below", (0.0,), False),
    "hinge": ("below", HINGE_ROTATIONS, True),
}


def check_genotype(genotype: Genotype) -> None:
    """ValueError naming the first rule broken (and the node, e.g. body/front/sides) unless `genotype` is one
    the operators could have made: the rules are `_genotype_rules` and, for every node, `_node_rules`. At most
    MAX_GENOTYPE_SIZE nodes (an add keeps at most that many modules, a remove deletes nodes; so depth below it);
    a module count above it is accepted (a remove that moves a central node into the core's pair doubles its
    subtree), and so is a moved node's stale `central` flag."""
    _first_broken(_genotype_rules(genotype), "genotype: ")
    genes, stack, count = set(), [(genotype.body, None, None, "body")], 0  # (node, parent, its slot, where)
    while stack:
        node, parent, slot, where = stack.pop()
        count += 1
        if count > MAX_GENOTYPE_SIZE:
            raise ValueError(f"genotype: more than {MAX_GENOTYPE_SIZE} nodes")
        _first_broken(_node_rules(node, parent, slot, where, genes, genotype.next_gene), "genotype: ")
        if node.type == "hinge":
            genes.add(node.gene)
        stack += [(child, node, s, f"{where}/{s}") for s, child in node.children]


def _first_broken(rules, prefix: str) -> None:
    """ValueError prefix + refusal of the first (holds, refusal) of `rules` that does not hold."""
    for holds, refusal in rules:
        if not holds:
            raise ValueError(prefix + refusal)


def _genotype_rules(g: Genotype):
    """(holds, refusal) of what a genotype is, in order (each assumes the ones before it hold)."""
    yield isinstance(g, Genotype) and isinstance(g.body, Node), "not a Genotype"
    yield isinstance(g.alternating, bool), f"alternating is {g.alternating!r}, not true or false"
    yield (not isinstance(g.next_gene, bool) and isinstance(g.next_gene, int) and g.next_gene >= 0,
           f"next_gene is {g.next_gene!r}, not a non-negative integer")


def _node_rules(node: Node, parent: Node | None, slot: str | None, where: str, genes: set, next_gene: int):
    """(holds, refusal) of what a node of a genotype is, in order (each assumes the ones before it hold):
    its type in its place (MAY_HOLD); `central` flags that adds and removes can leave (the core central, no
    central node below an off-plane one: a node is created off the plane below one, and a remove moves a node
    only up its own branch; none in a brick's mirrored pair: only the core's pair can receive a moved central
    node, a spine brick's front child, SPEC §5 rule iii); its rotation; a hinge's gene unique and below
    next_gene, its N_PARAMS parameters in [0, 1], nothing of either elsewhere; children in the slots of its
    type and flag (slots()), each once, in any order."""
    place = "root" if parent is None else "below"
    kind = node.type if isinstance(node, Node) else type(node).__name__
    yield (isinstance(node, Node) and MAY_HOLD.get(node.type, ("",))[0] == place,
           f"{where} is a {kind!r}, not {'the core' if place == 'root' else 'a brick or hinge'}")
    _, rotations, has_gene = MAY_HOLD[node.type]
    yield isinstance(node.central, bool), f"{where}'s central flag is {node.central!r}, not true or false"
    yield parent is not None or node.central, "the core is not central"
    yield parent is None or parent.central or not node.central, f"{where} is central below an off-plane node"
    yield (not (node.central and slot == PAIR and parent.type != "core"),
           f"{where} is central in a brick's mirrored pair")
    yield (_finite_number(node.rotation) and node.rotation in rotations,
           f"{where}'s rotation {node.rotation!r} is not {' or '.join(f'{r!r}' for r in rotations)}")
    if has_gene:
        yield (not isinstance(node.gene, bool) and isinstance(node.gene, int) and 0 <= node.gene < next_gene,
               f"{where}'s gene {node.gene!r} is not an integer in 0..next_gene-1")
        yield node.gene not in genes, f"{where}'s gene {node.gene} is used twice"
        yield (isinstance(node.params, tuple) and valid_params(node.params),
               f"{where}'s params {node.params!r} are not {N_PARAMS} numbers in [0, 1]")
    yield has_gene or node.gene is None and node.params is None, f"{where} is a {node.type} with a gene or params"
    yield (isinstance(node.children, tuple) and all(isinstance(c, tuple) and len(c) == 2 for c in node.children),
           f"{where}'s children are not (slot, node) pairs")
    options, names = slots(node.type, node.central), [s for s, _ in node.children]
    wrong = next((s for s in names if s not in options), None)
    yield wrong is None, (f"{where} (a{' central' if node.central else 'n off-plane'} {node.type}) has no slot "
                          f"{wrong!r}: {', '.join(options)}")
    yield len(set(names)) == len(names), f"{where}'s slots {names} are repeated"


def check_tree(tree) -> None:
    """ValueError (naming the node, e.g. body/right/left) unless `tree` is a body tree simulation.py can
    build faithfully (penguin.json vocabulary): a core root, bricks and hinges below it on faces their
    parent has (FACES), rotations (required below the core) multiples of π/2, at most MAX_MODULES
    modules (so depth below MAX_MODULES) in distinct grid cells. Other keys are ignored."""
    _check_node_dicts(tree, None, "body tree", MAX_MODULES, "modules")
    stack = [(tree, "body", True)]
    while stack:
        node, where, root = stack.pop()
        if node.get("type") not in (("core",) if root else ("brick", "hinge")):
            raise ValueError(f"body tree: {where} is a {node.get('type')!r}, not "
                             f"{'a core' if root else 'a brick or hinge'}")
        if not root and "rotation" not in node:
            raise ValueError(f"body tree: {where} has no rotation")
        rotation = node.get("rotation", 0.0)
        try:
            quarter_turns(rotation if _finite_number(rotation) else math.nan)
        except ValueError:
            raise ValueError(f"body tree: {where}'s rotation {rotation!r} is not a multiple of π/2") from None
        for face in node.get("children", {}):
            if face not in FACES[node["type"]]:
                raise ValueError(f"body tree: {where} (a {node['type']}) has no face {face!r}: "
                                 f"{', '.join(FACES[node['type']])}")
        stack += [(child, f"{where}/{face}", False) for face, child in node.get("children", {}).items()]
    cells = [cell for _, cell, _ in module_poses(tree)]
    if len(set(cells)) < len(cells):
        twice = next(cell for cell in cells if cells.count(cell) > 1)
        raise ValueError(f"body tree: two modules in grid cell {twice}")


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("genotype.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
