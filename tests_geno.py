"""Tests of genotype.py (SPEC §5, §11): development against Revolve2's compiled penguin, mirror
symmetry and parameter bookkeeping of random and mutated bodies, the mutation operators, JSON,
and the tree edit distance against a naive recursive oracle."""
import hashlib
import json
import math
from collections import Counter
from functools import lru_cache

import mujoco
import numpy as np
import pytest

from genotype import (
    MAX_MODULES, MIRROR, Genotype, Node, child_frame, develop, from_json, gene_ids, genotype_size,
    module_poses, mutate, params_of, params_vector, random_genotype, random_walk_add, remove_node,
    to_json, tree_edit_distance,
)
import genotype

PENGUIN_JSON = "data/penguin.json"
PENGUIN_XML = "data/penguin_revolve2.xml"


### helpers


def hinge(gene, rotation=0.0, **children):
    return Node("hinge", rotation, gene, (0.1 * gene, 0.5, 0.9), _ordered(children))


def brick(**children):
    return Node("brick", children=_ordered(children))


def core(alternating=False, **children):
    genes = [n.gene for _, n, _ in genotype._walk(Node("core", children=_ordered(children))) if n.gene is not None]
    return Genotype(Node("core", children=_ordered(children)), alternating, max(genes, default=-1) + 1)


def _ordered(children):
    return tuple(sorted(children.items(), key=lambda item: genotype.SLOT_ORDER.index(item[0])))


def shape(node):
    """Structure without controller parameters."""
    return (node.type, node.rotation, node.gene, tuple((s, shape(c)) for s, c in node.children))


def check_body(g):
    """Every property a developed body must have; returns the body."""
    body = develop(g)
    poses = module_poses(body.tree)
    cells = [cell for _, cell, _ in poses]
    assert len(poses) == body.n_modules <= MAX_MODULES
    assert len(set(cells)) == len(cells)  # one module per cell
    # mirror symmetry in the core frame: types and positions under y -> -y
    by_cell = {cell: (node, frame) for node, cell, frame in poses}
    for node, (x, y, z), frame in poses:
        twin, twin_frame = by_cell[(x, -y, z)]
        assert twin["type"] == node["type"]
        assert np.array_equal(twin_frame[:, 0], MIRROR @ frame[:, 0])
        if node["type"] == "hinge" and y != 0:  # exact reflection: equal targets, mirror motions
            assert np.array_equal(twin_frame, MIRROR @ frame @ MIRROR)
        assert round(node["rotation"] / (math.pi / 2)) * math.pi / 2 == pytest.approx(node["rotation"])
    # hinge list: pre-order of the tree, genes and cells of the tree nodes
    hinge_nodes = [(node, cell) for node, cell, _ in poses if node["type"] == "hinge"]
    assert [h.gene for h in body.hinges] == [node["gene"] for node, _ in hinge_nodes]
    assert [h.cell for h in body.hinges] == [cell for _, cell in hinge_nodes]
    assert all(h.mirrored == (h.cell[1] < 0) for h in body.hinges)
    # every physical hinge maps to exactly one parameter set, none is orphaned
    genes = gene_ids(g)
    n_genotype_hinges = sum(n.type == "hinge" for _, n, _ in genotype._walk(g.body))
    assert len(genes) == len(set(genes)) == n_genotype_hinges
    assert set(params_of(g)) == set(genes)
    assert params_vector(g).shape == (3 * len(genes),)
    assert all(0.0 <= p <= 1.0 for params in params_of(g).values() for p in params)
    copies = Counter((h.gene, h.mirrored) for h in body.hinges)
    assert set(gene for gene, _ in copies) <= set(genes) and max(copies.values(), default=1) == 1
    assert all(g.next_gene > gene for gene in genes)
    return body


### frames: oracle = the MJCF Revolve2 compiled for data/penguin.json

CORE_HALF, BRICK_HALF = 0.0445, 0.03015  # m, SPEC §2
JOINT_OFFSET, HINGE_LENGTH = 0.034525, 0.083675  # m beyond the parent face: joint, attachment face


def test_face_frames_reproduce_revolve2_joints():
    """Joint anchors and axes (with sign) from genotype's face frames and rolls match the model
    Revolve2 compiled for the penguin."""
    with open(PENGUIN_JSON) as f:
        tree = json.load(f)["body"]
    ours = []

    def visit(node, entry, frame):  # entry: centre of the parent face the module sits on
        centre = {"core": entry, "brick": entry + BRICK_HALF * frame[:, 0]}.get(node["type"])
        if node["type"] == "hinge":
            ours.append((entry + JOINT_OFFSET * frame[:, 0], frame[:, 1]))
        for face, child in node.get("children", {}).items():
            f = child_frame(frame, face, child["rotation"])
            if node["type"] == "hinge":
                child_entry = entry + HINGE_LENGTH * frame[:, 0]
            else:
                child_entry = centre + {"core": CORE_HALF, "brick": BRICK_HALF}[node["type"]] * f[:, 0]
            visit(child, child_entry, f)

    visit(tree, np.zeros(3), np.eye(3))
    model = mujoco.MjModel.from_xml_path(PENGUIN_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    core_body = data.body("mbs1/")
    R, p = core_body.xmat.reshape(3, 3), core_body.xpos
    theirs = [(R.T @ (data.xanchor[j] - p), R.T @ data.xaxis[j])
              for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(theirs) == len(ours) == 12
    for anchor, axis in theirs:
        distance, our_axis = min((np.linalg.norm(a - anchor), ax) for a, ax in ours)
        assert distance < 1e-4
        np.testing.assert_allclose(our_axis, axis, atol=1e-6)


def test_module_poses_of_penguin_are_distinct_cells():
    with open(PENGUIN_JSON) as f:
        poses = module_poses(json.load(f)["body"])
    assert len(poses) == 1 + 6 + 12 and len({cell for _, cell, _ in poses}) == len(poses)


### development on hand-built genotypes


def test_mirrored_hinge_rotation_and_faces():
    body = develop(core(sides=hinge(0, math.pi / 2, attachment=brick())))
    children = body.tree["children"]
    assert list(children) == ["left", "right"]
    assert children["left"]["rotation"] == pytest.approx(math.pi / 2)
    assert children["right"]["rotation"] == pytest.approx(3 * math.pi / 2)
    assert [(h.gene, h.mirrored, h.cell) for h in body.hinges] == [(0, False, (0, 1, 0)), (0, True, (0, -1, 0))]
    assert body.tree["children"]["left"]["gene"] == 0


def test_pair_stays_lateral_below_a_rolled_spine_hinge():
    """core front -> hinge(π/2) -> central brick with sides and up: sides at y = ±1, up at z = +1."""
    g = core(front=hinge(0, math.pi / 2, attachment=brick(sides=brick(), up=brick())))
    body = check_body(g)
    cells = {cell: node["type"] for node, cell, _ in module_poses(body.tree)}
    assert cells == {(0, 0, 0): "core", (1, 0, 0): "hinge", (2, 0, 0): "brick",
                     (2, 1, 0): "brick", (2, -1, 0): "brick", (2, 0, 1): "brick"}
    spine_brick = body.tree["children"]["front"]["children"]["attachment"]
    assert spine_brick["rotation"] == pytest.approx(3 * math.pi / 2)  # undoes the hinge's roll


def test_back_spine_pair_first_copy_is_on_the_left():
    body = check_body(core(back=brick(sides=hinge(0))))
    assert [(h.mirrored, h.cell) for h in body.hinges] == [(False, (-1, 1, 0)), (True, (-1, -1, 0))]


def test_collision_skips_the_node_and_its_subtree():
    # core sides: brick at (0, 1, 0) facing +y; its right face points +x: (1, 1, 0); that brick's
    # right face points -y: (1, 0, 0), where both copies would meet, so it is not placed.
    g = core(sides=brick(right=brick(right=brick(front=hinge(0)))))
    body = check_body(g)
    assert body.n_modules == 5 and body.hinges == ()
    # breadth-first: the front brick's pair takes (1, ±1, 0) before the side brick's child
    g = core(front=brick(sides=hinge(0)), sides=brick(right=brick()))
    body = check_body(g)
    assert body.n_modules == 6 and [h.cell for h in body.hinges] == [(1, 1, 0), (1, -1, 0)]


def brick_chain(n):
    """n bricks, each in the front slot of the previous one."""
    chain = brick()
    for _ in range(n - 1):
        chain = brick(front=chain)
    return chain


def test_module_cap():
    assert check_body(core(front=brick_chain(30))).n_modules == MAX_MODULES
    # 3 central modules + 9 mirrored pairs: the 9th pair would make 21, so it is not placed
    assert check_body(core(front=brick_chain(2), sides=brick_chain(9))).n_modules == 19


### random bodies and mutation chains


@pytest.mark.slow
def test_random_bodies():
    rng = np.random.default_rng(3)
    sizes = Counter()
    for _ in range(500):
        g = random_genotype(rng)
        body = check_body(g)
        assert 15 <= body.n_modules <= 20 and body.n_modules == genotype_size(g)
        sizes[body.n_modules] += 1
    assert set(sizes) == set(range(15, 21)) and min(sizes.values()) > 40  # uniform target size


@pytest.mark.slow
def test_mutation_chains():
    """1 000 successive mutations from each of 5 random bodies; every body is valid; gene
    identities are never reused along the lineage."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        parent = random_genotype(rng)
        seen = set(gene_ids(parent))
        for _ in range(1000):
            child = mutate(parent, rng)
            assert genotype_size(child) <= MAX_MODULES
            check_body(child)
            new = set(gene_ids(child)) - set(gene_ids(parent))
            assert not new & seen and all(gene >= parent.next_gene for gene in new)
            seen |= new
            parent = child


def _lineage(seed, n):
    rng = np.random.default_rng(seed)
    g = random_genotype(rng)
    out = [g]
    for _ in range(n - 1):
        g = mutate(g, rng)
        out.append(g)
    return out


def test_body_mutations_keep_parameters_by_identity():
    rng = np.random.default_rng(11)
    kinds = Counter()
    for parent in _lineage(5, 40):
        for _ in range(25):
            child = genotype._mutate_body(parent, rng)
            before, after = params_of(parent), params_of(child)
            if child.alternating != parent.alternating:  # phase switch changes nothing else
                kinds["phase"] += 1
                assert child.body == parent.body and child.next_gene == parent.next_gene
            elif genotype_size(child) > genotype_size(parent) or child.next_gene > parent.next_gene:
                kinds["add"] += 1
                assert set(before) <= set(after)
                assert {k: after[k] for k in before} == before
                new = set(after) - set(before)
                assert new == set(range(parent.next_gene, child.next_gene))
            else:
                kinds["remove"] += 1
                assert set(after) <= set(before)
                assert after == {k: before[k] for k in after}
                assert genotype_size(child) < genotype_size(parent) or genotype_size(parent) == 1
    n = sum(kinds.values())
    assert abs(kinds["phase"] / n - 0.10) < 0.03 and abs(kinds["add"] / n - 0.45) < 0.05


def test_remove_splices_a_hinge_and_drops_exactly_its_parameters():
    g = core(front=hinge(0, attachment=hinge(1, attachment=brick())), back=hinge(2))
    child = remove_node(g, ("front",))
    assert shape(child.body.child("front")) == shape(hinge(1, attachment=brick()))
    assert params_of(child) == {k: v for k, v in params_of(g).items() if k != 0}


def test_remove_drops_children_that_would_change_slot_type():
    # the pair below a central brick cannot move into the core's single front slot
    g = core(front=brick(sides=hinge(0), up=hinge(1)))
    assert shape(remove_node(g, ("front",)).body) == shape(core(front=hinge(1)).body)
    g = core(front=brick(sides=hinge(0)))
    assert remove_node(g, ("front",)).body == Node("core") and gene_ids(remove_node(g, ("front",))) == ()
    # off the plane any child fits: the first one in slot order takes the place
    g = core(sides=brick(left=hinge(0), up=brick()))
    assert shape(remove_node(g, ("sides",)).body) == shape(core(sides=hinge(0)).body)


def test_random_walk_add_puts_one_fresh_leaf():
    rng = np.random.default_rng(2)
    g = core(front=brick(), sides=hinge(0))
    for _ in range(200):
        child = random_walk_add(g, rng)
        assert tree_edit_distance(g, child) == 1
        assert genotype_size(child) - genotype_size(g) in (1, 2)
        assert child.next_gene - g.next_gene == len(gene_ids(child)) - len(gene_ids(g))


def test_controller_mutation_noise_and_clipping():
    rng = np.random.default_rng(4)
    g = core(front=hinge(0, attachment=hinge(1)), sides=hinge(2))
    before = params_vector(g)
    deltas = []
    for _ in range(300):
        child = mutate(g, rng)
        after = np.array([params_of(child)[k] for k in gene_ids(g) if k in params_of(child)])
        kept = np.array([params_of(g)[k] for k in gene_ids(g) if k in params_of(child)])
        assert np.all((0 <= after) & (after <= 1))
        deltas.append((after - kept)[(after > 0) & (after < 1)])
    deltas = np.concatenate(deltas)
    assert abs(deltas.std() - 0.1) < 0.01 and abs(deltas.mean()) < 0.01
    assert np.array_equal(before, params_vector(g))  # the parent is not changed


def test_same_seed_same_offspring():
    parent = random_genotype(np.random.default_rng(8))
    assert random_genotype(np.random.default_rng(8)) == parent
    a = mutate(parent, np.random.default_rng(9))
    b = mutate(parent, np.random.default_rng(9))
    assert a == b and to_json(a) == to_json(b)
    assert mutate(parent, np.random.default_rng(10)) != a


### JSON


def test_json_round_trip():
    for g in _lineage(1, 50):
        text = to_json(g)
        assert from_json(text) == g and to_json(from_json(text)) == text
        assert json.dumps(develop(from_json(text)).tree) == json.dumps(develop(g).tree)


def test_seeded_regression():
    """A fixed seed gives a fixed genotype, body and offspring (pinned once, sha256 of the JSON)."""
    rng = np.random.default_rng(2025)
    g = random_genotype(rng)
    child = mutate(g, rng)
    assert (genotype_size(g), gene_ids(g), g.alternating) == (17, (0, 1, 2, 3, 4), True)
    assert _sha256(to_json(g)) == "1d6efe9f03a24db760b95e86f66ea49607ae5e4354fd6dcfe3c7db4507283a99"
    assert _sha256(json.dumps(develop(g).tree)) == "abcb48b797da2480d5c0d81a979bc498681ae8541dc798b13437ef26493ec3a3"
    assert _sha256(to_json(child)) == "999c11eb83bf07625d414cd6a885d18ef724ecef727dc3e1d0baa15ebeb598f1"


def _sha256(text):
    return hashlib.sha256(text.encode()).hexdigest()


### tree edit distance


def _as_tree(node):
    return (node.type, tuple(_as_tree(c) for _, c in node.children))


@lru_cache(maxsize=None)
def _forest_distance(f, g):
    """Naive recursive ordered forest edit distance (unit costs): the oracle."""
    if not f and not g:
        return 0
    if not f:
        return 1 + _forest_distance((), g[:-1] + g[-1][1])
    if not g:
        return 1 + _forest_distance(f[:-1] + f[-1][1], ())
    (a, a_children), (b, b_children) = f[-1], g[-1]
    return min(
        1 + _forest_distance(f[:-1] + a_children, g),
        1 + _forest_distance(f, g[:-1] + b_children),
        (a != b) + _forest_distance(a_children, b_children) + _forest_distance(f[:-1], g[:-1]),
    )


def oracle_distance(a, b):
    return _forest_distance((_as_tree(a.body),), (_as_tree(b.body),))


def test_tree_edit_distance_hand_computed():
    chain = core(front=brick(front=brick(front=brick())))
    star = core(front=brick(), back=brick(), sides=brick())
    cases = [
        (core(front=brick(front=hinge(0))), core(front=hinge(0, attachment=brick())), 2),  # 2 relabels
        (core(front=brick(), back=brick()), core(sides=brick()), 1),  # one brick deleted
        (chain, star, 4),  # a chain and a star share only one brick under the core
        (core(front=brick()), core(back=brick()), 0),  # ordered trees: slot names are not labels
        (core(), core(front=brick(up=hinge(0), down=hinge(1))), 3),
        (core(front=hinge(0), sides=brick()), core(front=hinge(0, math.pi / 2), sides=brick()), 0),
    ]
    for a, b, expected in cases:
        assert tree_edit_distance(a, b) == expected == oracle_distance(a, b)


def test_tree_edit_distance_properties():
    lineage = _lineage(6, 30)
    rng = np.random.default_rng(0)
    others = [random_genotype(rng) for _ in range(10)]
    pool = lineage + others
    for g in pool:
        assert tree_edit_distance(g, g) == 0
        flipped = Genotype(g.body, not g.alternating, g.next_gene)
        assert tree_edit_distance(g, flipped) == 0
    for _ in range(100):
        a, b, c = (pool[i] for i in rng.choice(len(pool), 3, replace=False))
        ab, bc, ac = tree_edit_distance(a, b), tree_edit_distance(b, c), tree_edit_distance(a, c)
        assert ab == tree_edit_distance(b, a)
        assert ac <= ab + bc
    # a single leaf removed
    for g in lineage[:5]:
        leaves = [path for path, node, _ in genotype._walk(g.body) if path and not node.children]
        assert leaves and all(tree_edit_distance(g, remove_node(g, leaf)) == 1 for leaf in leaves)


def test_tree_edit_distance_matches_oracle_on_small_trees():
    rng = np.random.default_rng(12)
    for _ in range(150):
        a, b = core(), core()
        for _ in range(rng.integers(0, 7)):
            a = random_walk_add(a, rng)
        for _ in range(rng.integers(0, 7)):
            b = random_walk_add(b, rng)
        assert tree_edit_distance(a, b) == oracle_distance(a, b)


### cross-check with the robot model (simulation.py, through the interface contract)


def test_equal_targets_give_mirror_image_motion():
    """Bodies whose central hinges all pitch are mirror-symmetric in motion too: with equal
    targets on every hinge the core never leaves the mirror plane."""
    from controllers import n_control_calls
    from simulation import compile_robot, run_episode

    rng = np.random.default_rng(3)
    duration_s, checked = 2.0, 0
    while checked < 3:
        body = develop(random_genotype(rng))
        sideways_on_plane = [node for node, cell, frame in module_poses(body.tree)
                             if node["type"] == "hinge" and cell[1] == 0 and frame[1, 1] == 0]
        if sideways_on_plane or not body.hinges:
            continue
        k = np.arange(n_control_calls(duration_s))[:, None]  # (n_calls, 1)
        targets = np.repeat(0.8 * np.sin(0.2 * k), len(body.hinges), axis=1)  # (n_calls, H)
        trajectory = run_episode(compile_robot(body.tree, "flat"), targets, duration_s).trajectory
        assert np.abs(trajectory[:, 1]).max() < 1e-9
        assert np.abs(trajectory[:, [0, 2]] - trajectory[0, [0, 2]]).max() > 1e-3  # it did move
        checked += 1
