"""Tests of model.py / data.py / export.py against hand-computed values and a second, literal implementation.

Run: ``python tools/reference/test_model.py`` (needs torch; plain asserts, pytest not required).
The second implementation (:func:`literal_forward`) follows docs/MODEL.md point by point with Python loops,
dictionaries and numpy f32 arithmetic; it shares no code with model.py's batched torch version.
"""

import contextlib
import math
import os
import sys
import tempfile

import numpy as np
import torch
from safetensors.numpy import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import export as E  # noqa: E402
import model as M  # noqa: E402
import qat as Q  # noqa: E402

f32 = np.float32


# ------------------------------------------------------------------------------------------------ scene builders


def make_scene(instances, sid=0):
    """instances: list of (kind, [(x, y, t), ...], [(x, y, t), ...] future)."""
    kind, track, po, xy, fr, fo, fxy, ffr = [], [], [0], [], [], [0], [], []
    for n, (k, pts, fut) in enumerate(instances):
        kind.append(k)
        track.append(n)
        for x, y, t in pts:
            xy.append((x, y))
            fr.append(t)
        for x, y, t in fut:
            fxy.append((x, y))
            ffr.append(t)
        po.append(len(xy))
        fo.append(len(fxy))
    return D.Scene(
        id=sid,
        name="",
        kind=np.array(kind, np.uint8),
        track=np.array(track, np.int64),
        point_offsets=np.array(po, np.int64),
        xy=np.array(xy, np.float64).reshape(-1, 2),
        frame=np.array(fr, np.int32),
        future_offsets=np.array(fo, np.int64),
        future_xy=np.array(fxy, np.float64).reshape(-1, 2),
        future_frame=np.array(ffr, np.int32),
    )


def random_scene(rng, n_agents=8, n_lanes=10, spread=12.0, sid=0):
    """A random scene near (500, -300) with a moving target, agents with gaps and lanes (some out of the crop)."""
    base = np.array([500.0, -300.0])
    inst = []
    v = rng.normal(0, 0.8, 2)
    tgt = [(*(base + v * (t - 19) + rng.normal(0, 0.05, 2)), t) for t in range(20)]
    fut = [(*(base + v * (t - 19)), t) for t in range(20, 50)]
    lanes = []
    for _ in range(n_lanes):
        st = base + rng.uniform(-spread, spread, 2)
        d = rng.normal(0, 1, 2)
        d /= np.linalg.norm(d)
        m = int(rng.integers(1, 25))
        step = rng.choice([0.15, 0.5, 1.0])
        pts = [(*(st + d * step * k), 0) for k in range(m)]
        lanes.append((2, pts, []))
    agents = []
    for a in range(n_agents):
        p0 = base + rng.uniform(-spread, spread, 2)
        va = rng.normal(0, 0.5, 2)
        frames = sorted(rng.choice(20, size=int(rng.integers(1, 21)), replace=False).tolist())
        pts = [(*(p0 + va * t), t) for t in frames]
        futs = [(*(p0 + va * t), t) for t in range(20, 50)] if a % 3 else []
        agents.append((1, pts, futs))
    # one agent far outside the crop
    agents.append((1, [(*(base + [200.0, 0.0]), 5)], []))
    order = lanes[:3] + [(0, tgt, fut)] + agents + lanes[3:]
    return make_scene(order, sid)


# ------------------------------------------------------------------------------------------ literal second method


def relu(x):
    return np.maximum(x, f32(0))


def lin(sd, name, x):
    w = sd[name + ".weight"].astype(f32)
    b = sd[name + ".bias"].astype(f32)
    return (w @ x.astype(f32) + b).astype(f32)


def literal_ball(P, i, r, ns):
    r32 = f32(r)
    r2 = f32(r32 * r32)
    cand = []
    for j in range(len(P)):
        ex = f32(P[j, 0] - P[i, 0])
        ey = f32(P[j, 1] - P[i, 1])
        d2 = f32(f32(ex * ex) + f32(ey * ey))
        if d2 <= r2:
            cand.append((float(d2), float(P[j, 0]), float(P[j, 1]), j))
    cand.sort()
    return [c[3] for c in cand[:ns]]


def literal_forward(sd, cfg, inp):
    """MODEL.md section 3 for one scene, point by point. Returns (traj [A,K,T,2], disp [A,K], blocks)."""
    P = inp.positions
    n = len(P)
    F = inp.features.astype(f32)
    blocks = []
    for b in range(4):
        p = f"blocks.{b}."
        r = cfg["radii"][b]
        s = f32(cfg["voxel_sizes"][b])
        # point branch
        pt = []
        for i in range(n):
            best = None
            for j in literal_ball(P, i, r, cfg["nsample"]):
                off = np.array([f32(P[j, 0] - P[i, 0]) / f32(r), f32(P[j, 1] - P[i, 1]) / f32(r)], f32)
                h = relu(lin(sd, p + "point", np.concatenate([off, F[j]])))
                best = h if best is None else np.maximum(best, h)
            pt.append(best)
        pt = np.array(pt)
        # voxel branch
        vox = {}
        vidx = []
        for i in range(n):
            v = (int(math.floor(f32(P[i, 0]) / s)), int(math.floor(f32(P[i, 1]) / s)))
            vidx.append(v)
            vox.setdefault(v, []).append(i)
        V1, U = {}, {}
        for v, members in vox.items():
            v0 = (np.sum([F[i] for i in members], axis=0) / f32(len(members))).astype(f32)
            V1[v] = relu(lin(sd, p + "voxel.proj", v0))
            U[v] = relu(lin(sd, p + "voxel.down", V1[v]))
        wc = sd[p + "voxel.conv.weight"]
        bc = sd[p + "voxel.conv.bias"]
        V2 = {}
        for v in vox:
            acc = bc.astype(np.float64).copy()
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    nb = (v[0] + dx, v[1] + dy)
                    if nb in U:
                        acc += wc[(dy + 1) * 3 + (dx + 1)].astype(np.float64) @ U[nb]
            w2 = relu(acc.astype(f32))
            V2[v] = relu(V1[v] + lin(sd, p + "voxel.up", w2))
        vx = []
        for i in range(n):
            qx, qy = f32(P[i, 0]) / s, f32(P[i, 1]) / s
            e = np.array([2 * (qx - math.floor(qx)) - 1, 2 * (qy - math.floor(qy)) - 1], f32)
            vx.append(relu(lin(sd, p + "voxel.to_point", np.concatenate([V2[vidx[i]], e]))))
        vx = np.array(vx)
        S = np.array([relu(lin(sd, p + "fuse", np.concatenate([pt[i], vx[i]]))) for i in range(n)])
        # temporal
        O = S
        for j, t in enumerate(cfg["intervals"]):
            Ft = np.array([relu(lin(sd, p + f"temporal.mil.{j}", O[i])) for i in range(n)])
            groups = {}
            for i in range(n):
                groups.setdefault((int(inp.instance[i]), int(inp.key_frame[i]) // t), []).append(i)
            G = {k: np.mean([Ft[i] for i in m], axis=0) for k, m in groups.items()}
            O = np.array(
                [np.concatenate([G[(int(inp.instance[i]), int(inp.key_frame[i]) // t)], Ft[i]]) for i in range(n)]
            ).astype(f32)
        Q = {}
        for i in range(n):
            k = int(inp.instance[i])
            Q[k] = O[i] if k not in Q else np.maximum(Q[k], O[i])
        Fn = np.array([relu(lin(sd, p + "temporal.out", np.concatenate([Q[int(inp.instance[i])], O[i]]))) for i in range(n)])
        blocks.append((S, Fn))
        F = Fn
    trajs, disps = [], []
    for ins in inp.agent_instance:
        g = np.mean([F[i] for i in range(n) if inp.instance[i] == ins], axis=0).astype(f32)
        h = relu(lin(sd, "head.fc2", relu(lin(sd, "head.fc1", g))))
        trajs.append(lin(sd, "head.traj", h).reshape(cfg["modes"], cfg["horizon"], 2))
        disps.append(lin(sd, "head.disp", h))
    return np.array(trajs), np.array(disps), blocks


def assert_raises(fn, words: str, exc=ValueError):
    """``fn()`` raises ``exc`` whose message contains ``words``."""
    try:
        fn()
    except exc as err:
        assert words in str(err), err
        return
    raise AssertionError(f"no {exc.__name__} naming {words!r}")


def small_cfg():
    return M.make_config(width=16, bottleneck=8, temporal=8, head=32, nsample=5, radii=[0.6, 1.2, 2.4, 4.8],
                         voxel_sizes=[0.5, 1.0, 1.0, 2.0], intervals=[2, 4, 16], modes=3)


def assert_close(a, b, rel=1e-4, abs_=1e-5, what=""):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, (what, a.shape, b.shape)
    err = np.abs(a - b)
    ok = err <= abs_ + rel * np.abs(b)
    assert ok.all(), f"{what}: max err {err.max()} at {np.unravel_index(np.argmax(err), err.shape)}"


# ---------------------------------------------------------------------------------------------------------- tests


def test_heading_rule_and_frame():
    # target moves along +y; the t = 18 point is only 0.3 m back (jitter), t = 17 is 0.6 m back -> heading from t=17
    pts = [(10.0, 9.0, 16), (10.0, 9.4, 17), (10.0, 9.7, 18), (10.0, 10.0, 19)]
    sc = make_scene([(2, [(10.0, 12.0, 0), (10.0, 14.0, 0)], []), (0, pts, [])])
    inp = M.preprocess(sc)
    assert np.allclose(inp.origin, [10.0, 10.0])
    assert np.allclose(inp.rotation, [0.0, 1.0])  # h = (0, 0.6) -> c = 0, s = 1
    # lane point (10, 12) is 2 m ahead of the target: local (2, 0)
    assert_close(inp.positions[0], [2.0, 0.0], 0, 1e-6)
    # the target's t=17 point is 0.6 m behind: local (-0.6, 0)
    assert_close(inp.positions[3], [-0.6, 0.0], 0, 1e-6)
    # stationary target: fallback h = (1, 0)
    sc2 = make_scene([(0, [(3.0, 4.0, 18), (3.1, 4.0, 19)], [])])
    inp2 = M.preprocess(sc2)
    assert inp2.rotation.tolist() == [1.0, 0.0]
    assert_close(inp2.positions, [[-0.1, 0.0], [0.0, 0.0]], 0, 1e-6)


def test_features_crop_instances():
    tgt = [(0.0, 0.0, 17), (1.0, 0.0, 19)]  # heading +x (|h| = 1 >= 0.5)
    agent = [(47.0, 0.0, 3), (50.0, 0.0, 5), (49.5, 1.0, 6)]  # the last two are cropped (x > 48)
    gone = [(100.0, 0.0, 10)]  # disappears entirely
    lane = [(1.0, 2.0, 0), (4.0, 6.0, 0), (4.0, 6.0, 0)]  # segment 1: (3,4)/5, segment 2: zero length
    sc = make_scene([(1, gone, []), (2, lane, []), (0, tgt, []), (1, agent, [])])
    inp = M.preprocess(sc)
    assert inp.n_cropped == 3
    assert inp.instance.tolist() == [0, 0, 0, 1, 1, 2]  # lane 0, target 1, agent 2 (the far agent has no index)
    assert inp.instance_source.tolist() == [1, 2, 3]
    assert inp.agent_instance.tolist() == [1, 2]
    assert inp.key_frame.tolist() == [0, 0, 0, 17, 19, 3]
    F = inp.features
    # lane features: unit direction to the next point; last point: zero-length segment from the previous -> (0, 0)
    assert_close(F[0, 2:4], [0.6, 0.8], 0, 1e-7)
    assert_close(F[1, 2:4], [0.0, 0.0], 0, 0)
    assert_close(F[2, 2:4], [0.0, 0.0], 0, 0)
    # target: (dx, dy) = (1 - 0) / (19 - 17) = 0.5 per frame at its second point, 0 at its first
    assert_close(F[4, 2:4], [0.5, 0.0], 0, 1e-7)
    assert_close(F[3, 2:4], [0.0, 0.0], 0, 0)
    # local frame = world - (1, 0): the agent's first point is at (46, 0): x feature 46/48, time (3-19)/19
    assert_close(F[5], [46 / 48, 0, 0, 0, (3 - 19) / 19, 0, 1, 0], 0, 1e-6)
    assert_close(F[4], [0, 0, 0.5, 0, 0, 1, 0, 0], 0, 1e-7)
    assert_close(F[0, [4, 5, 6, 7]], [0, 0, 0, 1], 0, 0)
    # anchors: the target's t = 19 point (0, 0); the agent's last surviving point (46, 0)
    assert_close(inp.anchor, [[0, 0], [46, 0]], 0, 1e-6)


def test_raw_features_use_uncropped_neighbours():
    # the agent's first point is cropped; its second point's displacement still uses it
    tgt = [(0.0, 0.0, 18), (1.0, 0.0, 19)]
    agent = [(-49.0, 0.0, 2), (-46.0, 0.0, 5)]  # local x = -50 (cropped), -47
    inp = M.preprocess(make_scene([(0, tgt, []), (1, agent, [])]))
    assert inp.n_cropped == 1
    assert_close(inp.features[2, 2:4], [1.0, 0.0], 0, 1e-6)  # 3 m over 3 frames


def test_ball_query_selection_rule():
    P = torch.tensor(
        [[0.0, 0.0], [0.1, 0.0], [-0.1, 0.0], [0.0, 0.1], [0.0, -0.1], [0.3, 0.0], [0.0, 0.0], [0.2, 0.2]],
        dtype=torch.float32,
    )
    batch = torch.zeros(8, dtype=torch.long)
    nb = M.ball_query(P, batch, 0.25, 4)
    # point 0: candidates 0 and 6 (d2 = 0, x = 0, y = 0: index order), then the four at d2 = 0.01 ordered by
    # (x, y): 2 (-0.1, 0), 4 (0, -0.1), 3 (0, 0.1), 1 (0.1, 0); 5 and 7 are out (0.09 > 0.0625, 0.08 > 0.0625)
    assert nb[0].tolist() == [0, 6, 2, 4], nb[0].tolist()
    nb8 = M.ball_query(P, batch, 0.25, 8)
    assert nb8[0].tolist() == [0, 6, 2, 4, 3, 1, -1, -1]
    # point 5 (0.3, 0): itself, then 1 (d2 0.04), then 7 (0.01 + 0.04 = 0.05); 0 and 6 at 0.09 are out
    assert nb8[5].tolist()[:3] == [5, 1, 7] and nb8[5, 3] == -1
    # two scenes with identical points do not see each other
    P2 = torch.cat([P, P])
    b2 = torch.cat([batch, batch + 1])
    nb2 = M.ball_query(P2, b2, 0.25, 8)
    assert nb2[8].tolist() == [8, 14, 10, 12, 11, 9, -1, -1]
    # -0.0 and +0.0 compare equal: the tie between (-0, 0.1) and (+0, -0.1) goes to y
    P3 = torch.tensor([[0.0, 0.0], [-0.0, 0.1], [0.0, -0.1]], dtype=torch.float32)
    assert str(P3[1, 0].item()) == "-0.0"
    assert M.ball_query(P3, torch.zeros(3, dtype=torch.long), 0.2, 3)[0].tolist() == [0, 2, 1]


def test_ball_query_matches_brute_force():
    rng = np.random.default_rng(3)
    # clustered points with many exact ties (a grid) and random ones
    grid = np.stack(np.meshgrid(np.arange(-5, 6) * 0.1, np.arange(-5, 6) * 0.1), -1).reshape(-1, 2)
    P = np.concatenate([grid, rng.uniform(-1.5, 1.5, (300, 2)), grid[:20]]).astype(f32)
    for r, ns in ((0.2, 16), (0.4, 7), (1.6, 16)):
        nb = M.ball_query(torch.from_numpy(P), torch.zeros(len(P), dtype=torch.long), r, ns).numpy()
        for i in range(0, len(P), 7):
            want = literal_ball(P, i, r, ns)
            got = [j for j in nb[i] if j >= 0]
            assert got == want, (r, i, got, want)


def test_voxel_scatter_mean_and_offsets():
    # voxel size 0.5: (0.1, 0.1) and (0.4, 0.2) share voxel (0, 0); (-0.1, 0.3) is voxel (-1, 0); (0.6, 0) is (1, 0)
    P = torch.tensor([[0.1, 0.1], [0.4, 0.2], [-0.1, 0.3], [0.6, 0.0]], dtype=torch.float32)
    inv, keys, e = M.voxelize(P, torch.zeros(4, dtype=torch.long), 0.5)
    assert len(keys) == 3
    assert inv[0] == inv[1] and len({int(inv[0]), int(inv[2]), int(inv[3])}) == 3
    f = torch.tensor([[1.0, 2.0], [3.0, 6.0], [5.0, 5.0], [7.0, 0.0]])
    v0 = M.scatter_mean(f, inv, 3)
    assert_close(v0[inv[0]], [2.0, 4.0], 0, 0)
    assert_close(v0[inv[2]], [5.0, 5.0], 0, 0)
    # offsets: x = 0.1 -> 2 * 0.2 - 1 = -0.6; x = -0.1 -> -0.2 - (-1) = 0.8 -> 2 * 0.8 - 1 = 0.6
    assert_close(e[0], [-0.6, -0.6], 0, 1e-6)
    assert_close(e[2], [0.6, 2 * 0.6 - 1], 0, 1e-6)
    assert_close(e[3], [2 * 0.2 - 1, -1.0], 0, 1e-6)


def test_conv_offset_order():
    # voxels at (0,0), (1,0), (0,1), (-1,-1) (size 1); U = one-hot rows so W[k] picks identifiable values
    P = torch.tensor([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [-0.5, -0.5]], dtype=torch.float32)
    inv, keys, _ = M.voxelize(P, torch.zeros(4, dtype=torch.long), 1.0)
    nbr = M.conv_neighbours(keys)
    nv = len(keys)
    slot = {(0, 0): int(inv[0]), (1, 0): int(inv[1]), (0, 1): int(inv[2]), (-1, -1): int(inv[3])}
    c = M.SubmConv(4)
    with torch.no_grad():
        c.weight.zero_()
        c.bias.zero_()
        for k in range(9):
            c.weight[k] = torch.eye(4) * (k + 1)  # W[k] = (k + 1) I
    u = torch.zeros(nv, 4)
    for n, v in enumerate([(0, 0), (1, 0), (0, 1), (-1, -1)]):
        u[slot[v], n] = 1.0
    out = c(u, nbr)
    # at (0,0): itself k = 4 (weight 5) on channel 0; (1,0) is dx=+1,dy=0 -> k = 5 (weight 6) on channel 1;
    # (0,1) is dx=0,dy=+1 -> k = 7 (8) on channel 2; (-1,-1) is dx=-1,dy=-1 -> k = 0 (1) on channel 3
    assert out[slot[(0, 0)]].tolist() == [5.0, 6.0, 8.0, 1.0]
    # at (1,0): (0,0) is dx=-1 -> k = 3 (4) on channel 0, itself channel 1 (5); (0,1) is dx=-1,dy=+1 -> k = 6 (7)
    assert out[slot[(1, 0)]].tolist() == [4.0, 5.0, 7.0, 0.0]
    # at (-1,-1): only (0,0) at dx=+1,dy=+1 -> k = 8 (9); itself 5
    assert out[slot[(-1, -1)]].tolist() == [9.0, 0.0, 0.0, 5.0]
    # batch separation: the same voxels in scene 1 are not neighbours of scene 0
    inv2, keys2, _ = M.voxelize(torch.cat([P, P]), torch.tensor([0, 0, 0, 0, 1, 1, 1, 1]), 1.0)
    nb2 = M.conv_neighbours(keys2)
    assert len(keys2) == 8 and int((nb2 < 8).sum()) == int((nbr < nv).sum()) * 2


def test_mil_instance_time_keys():
    # one block's temporal module with identity-like weights: Cm = C = 1, intervals [2]
    tm = M.Temporal(1, 1, [2])
    with torch.no_grad():
        tm.mil[0].weight.fill_(1.0)
        tm.mil[0].bias.zero_()
        tm.out.weight.copy_(torch.tensor([[1000.0, 100.0, 10.0, 1.0]]))  # [Q_G, Q_F, G, F]
        tm.out.bias.zero_()
    s = torch.tensor([[1.0], [3.0], [5.0], [8.0], [2.0], [4.0]])
    ins = torch.tensor([0, 0, 0, 0, 1, 1])
    kt = torch.tensor([2, 3, 4, 19, 3, 0])
    out = tm(s, ins, kt, 2)[:, 0].tolist()
    # keys: (0, 1) (0, 1) (0, 2) (0, 9) (1, 1) (1, 0): means G = 2, 2, 5, 8, 2, 4 (instance 1 point 0 is alone
    # in key (1, 1) although instance 0 has the same time key). Instance max: Q_G = 8 / 4, Q_F = 8 / 4.
    G = [2, 2, 5, 8, 2, 4]
    F = [1, 3, 5, 8, 2, 4]
    QG = [8, 8, 8, 8, 4, 4]
    QF = [8, 8, 8, 8, 4, 4]
    want = [1000 * QG[i] + 100 * QF[i] + 10 * G[i] + F[i] for i in range(6)]
    assert out == want, (out, want)


def test_network_matches_literal_implementation():
    rng = np.random.default_rng(7)
    torch.manual_seed(0)
    cfg = small_cfg()
    net = M.TPCN(cfg)
    sd = {k: v.numpy() for k, v in net.state_dict().items()}
    sc = random_scene(rng, n_agents=6, n_lanes=8, spread=5.0)
    inp = M.preprocess(sc)
    assert 80 < len(inp.positions) < 400, len(inp.positions)
    with torch.no_grad():
        traj, disp, blocks = net(M.collate([inp]), return_blocks=True)
    lt, ld, lb = literal_forward(sd, cfg, inp)
    for b in range(4):
        assert_close(blocks[b][0].numpy(), lb[b][0], what=f"block {b} spatial")
        assert_close(blocks[b][1].numpy(), lb[b][1], what=f"block {b} temporal")
    assert_close(traj.numpy(), lt, what="traj")
    assert_close(disp.numpy(), ld, what="disp")


def test_batching_equals_single_scenes():
    rng = np.random.default_rng(11)
    torch.manual_seed(1)
    net = M.TPCN(small_cfg())
    inps = [M.preprocess(random_scene(rng, spread=4.0, sid=k)) for k in range(3)]
    with torch.no_grad():
        tb, db = net(M.collate(inps))
        singles = [net(M.collate([x])) for x in inps]
    ts = torch.cat([s[0] for s in singles])
    ds_ = torch.cat([s[1] for s in singles])
    assert_close(tb.numpy(), ts.numpy(), 1e-5, 1e-6, "batched traj")
    assert_close(db.numpy(), ds_.numpy(), 1e-5, 1e-6, "batched disp")


def test_postprocess_sort_and_world():
    inp = M.preprocess(make_scene([(0, [(10.0, 0.0, 18), (10.0, 1.0, 19)], [])]))  # heading +y: c = 0, s = 1
    traj = np.zeros((1, 3, 2, 2), f32)
    traj[0, :, 1] = [[1, 0], [2, 0], [3, 0]]
    disp = np.array([[0.5, -0.1, 0.5]], f32)
    d, loc, world, order = M.postprocess(traj, disp, inp)
    assert order[0].tolist() == [1, 0, 2]  # stable: the two 0.5 keep their order
    assert d[0].tolist() == [np.float32(-0.1), 0.5, 0.5]
    # local (2, 0) with c = 0, s = 1 -> world o + (0*2 - 1*0, 1*2 + 0) = (10, 3)
    assert np.allclose(world[0, 0, 1], [10.0, 3.0])


def test_state_dict_names_and_export_round_trip():
    torch.manual_seed(2)
    cfg = small_cfg()
    net = M.TPCN(cfg)
    want = E.expected_shapes(cfg)
    got = {k: list(v.shape) for k, v in net.state_dict().items()}
    assert got == want
    assert got["blocks.0.point.weight"] == [16, 10] and got["blocks.1.voxel.conv.weight"] == [9, 8, 8]
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "m.safetensors")
        E.export(net, path)
        back = M.load_weights(path)
        assert back.cfg == cfg
        x = M.collate([M.preprocess(random_scene(np.random.default_rng(5), spread=4.0))])
        with torch.no_grad():
            assert torch.equal(net(x)[0], back(x)[0])


def write_tpcnd(path, scenes):
    so, sid, kind, track, po, xy, fr, fo, fxy, ffr = [0], [], [], [], [0], [], [], [0], [], []
    for s in scenes:
        sid.append(s.id)
        for i in range(len(s.kind)):
            kind.append(s.kind[i])
            track.append(s.track[i])
            a, b = s.point_offsets[i], s.point_offsets[i + 1]
            xy.append(s.xy[a:b])
            fr.append(s.frame[a:b])
            po.append(po[-1] + b - a)
            a, b = s.future_offsets[i], s.future_offsets[i + 1]
            fxy.append(s.future_xy[a:b])
            ffr.append(s.future_frame[a:b])
            fo.append(fo[-1] + b - a)
        so.append(len(kind))
    t = {
        "scene_offsets": np.array(so, np.int64),
        "scene_id": np.array(sid, np.int64),
        "instance_kind": np.array(kind, np.uint8),
        "instance_track": np.array(track, np.int64),
        "point_offsets": np.array(po, np.int64),
        "point_xy": np.concatenate(xy).reshape(-1, 2).astype(np.float64),
        "point_frame": np.concatenate(fr).astype(np.int32),
        "future_offsets": np.array(fo, np.int64),
        "future_xy": np.concatenate(fxy).reshape(-1, 2).astype(np.float64),
        "future_frame": np.concatenate(ffr).astype(np.int32),
    }
    save_file(t, path, metadata={"format": "tpcn-dataset", "version": "1", "source": "test"})


@contextlib.contextmanager
def random_tpcnd(seed: int, first_id: int, n: int):
    """A temporary ``.tpcnd`` file of ``n`` ``random_scene``s (ids ``first_id``...): yields (path, scenes)."""
    rng = np.random.default_rng(seed)
    scenes = [random_scene(rng, sid=first_id + k) for k in range(n)]
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "t.tpcnd")
        write_tpcnd(path, scenes)
        yield path, scenes


def test_dataset_round_trip_supervision_and_augmentation():
    with random_tpcnd(9, 10, 3) as (path, scenes):
        ds = D.Dataset(path)
        assert len(ds) == 3
        s1 = ds.scene(1)
        assert s1.id == 11 and np.array_equal(s1.xy, scenes[1].xy) and np.array_equal(s1.kind, scenes[1].kind)
        smp = D.make_sample(s1)
        # the target (a straight line) has all 30 futures; its gt relative to its anchor (origin) is v * k rotated
        assert smp.mask[0] and smp.is_target[0] and not smp.is_target[1:].any()
        ti = s1.target()
        fut, _ = s1.future_of(ti)
        want = M.to_local(fut, smp.inp.origin, smp.inp.rotation)
        assert_close(smp.gt[0], want, 0, 1e-6)
        assert_close(np.linalg.norm(smp.gt[0, -1]), np.linalg.norm(fut[-1] - smp.inp.origin), 1e-5, 1e-5)
        # agents without futures are masked out
        for k, ins in enumerate(smp.inp.agent_instance[1:], start=1):
            src = smp.inp.instance_source[ins]
            assert smp.mask[k] == (s1.future_offsets[src + 1] - s1.future_offsets[src] == 30)
        # augmentation: seeded, keeps the origin, scales about it, drops about 10 % of points
        a1 = D.augment(s1, np.random.default_rng(4))
        a2 = D.augment(s1, np.random.default_rng(4))
        assert np.array_equal(a1.xy, a2.xy)
        o = smp.inp.origin
        txy, tfr = a1.observed_of(a1.target())
        assert np.array_equal(txy[tfr == 19][0], o)
        ratio = (a1.future_xy - o) / (s1.future_xy - o + 1e-300)
        good = np.abs(s1.future_xy - o) > 1e-3
        sc_ = ratio[good]
        assert np.allclose(sc_, sc_[0]) and 0.8 <= sc_[0] <= 1.25
        assert len(a1.xy) < len(s1.xy)
        assert a1.point_offsets[-1] == len(a1.xy)


def test_partial_loss_and_mirror():
    """--partial: restricted to fully observed agents the masked loss is the section 4 loss; a partial agent's
    loss counts only its known frames. --mirror reflects y about the target's t = 19 point."""
    import train as T

    with random_tpcnd(11, 20, 3) as (path, scenes):
        ds = D.Dataset(path)
        torch.manual_seed(0)
        m = M.TPCN(M.make_config(width=16, bottleneck=8, temporal=8, head=32))
        full = [D.make_sample(ds.scene(i)) for i in range(3)]
        part = [D.make_sample(ds.scene(i), partial=True) for i in range(3)]
        x, gt, mask, tgt = T.batch_tensors(full, "cpu")
        traj, disp = m(x)
        want = T.loss_fn(traj, disp, gt, mask, tgt, 4.0)
        _, gt2, _, tgt2 = T.batch_tensors(part, "cpu")
        fm, fu = T.batch_masks(part, "cpu")
        got = T.loss_fn(traj, disp, gt2, fu, tgt2, 4.0, fm, fu)
        assert_close(float(got[0]), float(want[0]), 1e-6, 1e-6)
        # one agent with frames 20..29 only: its reg term is the mean over those 10 frames of the best mode there
        a = int(np.nonzero(fu.numpy())[0][-1])
        fm1 = torch.zeros_like(fm[a : a + 1])
        fm1[0, :10] = True
        one = T.loss_fn(traj[a : a + 1], disp[a : a + 1], gt2[a : a + 1], torch.ones(1, dtype=torch.bool),
                        torch.zeros(1, dtype=torch.bool), 4.0, fm1, torch.zeros(1, dtype=torch.bool))
        tr, g = traj[a].detach().numpy(), gt2[a].numpy()
        k = int(np.argmin(np.linalg.norm(tr[:, 9] - g[9][None], axis=-1)))
        e = np.abs(tr[k, :10] - g[:10])
        sl1 = np.where(e < 1.0, 0.5 * e * e, e - 0.5).sum(-1).mean()
        assert_close(float(one[1]), sl1, 1e-5, 1e-5)
        assert float(one[2]) == 0.0  # no disp term without frame 49
        # --rank cls: the ranking term is the weighted mean of -log softmax(-disp)[k*], by hand with numpy
        cls = T.loss_fn(traj, disp, gt, mask, tgt, 4.0, rank="cls")
        assert_close(float(cls[1]), float(want[1]), 1e-6, 1e-6)  # the regression term is unchanged
        sel = mask.numpy()
        tr, dp, g = traj.detach().numpy()[sel], disp.detach().numpy()[sel], gt.numpy()[sel]
        ks = np.argmin(np.linalg.norm(tr[:, :, -1] - g[:, None, -1], axis=-1), axis=1)
        z = -dp - (-dp).max(1, keepdims=True)
        nll = -(z[np.arange(len(ks)), ks] - np.log(np.exp(z).sum(1)))
        wt = np.where(tgt.numpy()[sel], 4.0, 1.0)
        assert_close(float(cls[2]), float((wt * nll).sum() / wt.sum()), 1e-5, 1e-5)
        # mirroring: with a generator that mirrors, y is reflected about the origin's y, x unchanged
        s0 = ds.scene(0)
        for seed in range(20):
            a0 = D.augment(s0, np.random.default_rng(seed), keep=1.0, noise=0.0, scale=(1.0, 1.0), mirror=True)
            if not np.allclose(a0.xy[:, 1], s0.xy[:, 1]):
                o = D.make_sample(s0).inp.origin
                assert np.allclose(a0.xy[:, 1], 2 * o[1] - s0.xy[:, 1]) and np.allclose(a0.xy[:, 0], s0.xy[:, 0])
                assert np.allclose(a0.future_xy[:, 1], 2 * o[1] - s0.future_xy[:, 1])
                break
        else:
            raise AssertionError("no mirrored draw in 20 seeds")


def test_ablations_change_the_network():
    cfg = M.make_config(width=16, bottleneck=8, temporal=8, head=32)
    torch.manual_seed(0)
    base = M.TPCN(cfg)
    rng = np.random.default_rng(3)
    x = M.collate([M.preprocess(random_scene(rng, sid=1))])
    want = base(x)[0]
    for abl in M.ABLATIONS:
        m = M.TPCN(cfg, ablate=[abl])
        m.load_state_dict(base.state_dict())
        got = m(x)[0]
        assert not torch.allclose(got, want), abl
    try:
        M.TPCN(cfg, ablate=["no_head"])
    except ValueError as e:
        assert "no_head" in str(e)
    else:
        raise AssertionError("unknown ablation accepted")


def test_qat_hook_sites_and_identity():
    """The hook sees exactly the tensors that get their own int8 scale (QUANTIZATION.md), once each, and an
    identity hook leaves the network bit for bit unchanged."""
    cfg = M.make_config(width=16, bottleneck=8, temporal=8, head=32)
    torch.manual_seed(0)
    net = M.TPCN(cfg)
    x = M.collate([M.preprocess(random_scene(np.random.default_rng(5), sid=2))])
    with torch.no_grad():
        want = net(x)
        seen = []
        M.ACT_HOOK = lambda mod, tag, t: (seen.append((id(mod), tag)), t)[1]
        try:
            got = net(x)
        finally:
            M.ACT_HOOK = None
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    per_block = ["v1", "u", "w2", "v2", "pv", "s"] + [f"ft{j}" for j in range(len(cfg["intervals"]))] + ["out"]
    assert sorted(t for _, t in seen) == sorted(per_block * 4 + ["h1", "h2"]), seen
    assert len(set(seen)) == len(seen), "a tensor observed twice"


def test_qat_fake_quant_values_and_gradients():
    # weights: per output channel, max |w| / 127, ties away from zero, geometry columns untouched
    w = torch.tensor([[0.3, -7.0, 127.0, -2.5], [9.0, 9.0, -0.5, 1.5]])
    q = Q.fake_quant_weight("blocks.0.point.weight", w)
    assert torch.equal(q[:, :2], w[:, :2])
    s1 = 1.5 / 127  # row 0: scale 1 (max 127), -2.5 is a tie -> -3; row 1: -0.5 * 127 / 1.5 = -42.33 -> -42
    want = torch.tensor([[127.0, -3.0], [-42 * s1, 127 * s1]])
    assert torch.allclose(q[:, 2:], want, atol=1e-7), (q, want)
    assert torch.equal(Q.round_away(torch.tensor([0.5, 1.5, 2.5, -0.5, -2.5])), torch.tensor([1.0, 2, 3, -1, -3]))
    conv = torch.zeros(9, 2, 3)
    conv[4, 0, 1], conv[0, 0, 2], conv[8, 1, 0] = 2.0, 0.01, -3.0
    qc = Q.fake_quant_weight("blocks.0.voxel.conv.weight", conv)
    assert float(qc[0, 0, 2]) == float(torch.tensor(1.0) * 2.0 / 127)  # 0.635 levels -> 1 level of channel 0
    assert float(qc[8, 1, 0]) == -3.0
    # activations: running max with decay, straight-through gradient
    aq = Q.ActQuant(decay=0.5)
    mod = torch.nn.Identity()
    x = torch.tensor([0.0, 1.0, 0.3, 0.302, -0.26], requires_grad=True)
    y = aq(mod, "t", x)
    s = 1.0 / 255
    # 76.5 levels is a tie -> 77; 77.01 -> 77; the negative value clips to 0 (unsigned, as the core's ReLU outputs)
    assert torch.allclose(y, torch.tensor([0.0, 255 * s, 77 * s, 77 * s, 0.0]), atol=1e-7), y
    y.sum().backward()
    assert torch.equal(x.grad, torch.tensor([1.0, 1, 1, 1, 0]))
    # the residual's addends: the same grid, no clip
    z = aq.like(mod, "t", torch.tensor([-0.26, 2.0]))
    assert torch.allclose(z, torch.tensor([-66 * s, 510 * s]), atol=1e-7), z  # -66.3 -> -66
    aq(mod, "t", torch.tensor([0.1]))
    assert float(aq.amax[(id(mod), "t")]) == 0.5  # max(0.1, 0.5 * 1.0)
    mod.eval()
    aq(mod, "t", torch.tensor([4.0]))
    assert float(aq.amax[(id(mod), "t")]) == 0.5  # frozen outside training
    x = torch.tensor([4.0, 0.2502], requires_grad=True)
    y = aq(mod, "t", x)
    assert torch.allclose(y, torch.tensor([0.5, 128 * 0.5 / 255]), atol=1e-7), y  # saturated; 127.6 levels -> 128
    y.sum().backward()
    assert torch.equal(x.grad, torch.tensor([0.0, 1.0]))  # no gradient through the clip
    # 12-bit activations (the converter's --act-bits 12): 4095 levels on the same range
    a12 = Q.ActQuant(decay=0.5, bits=12)
    y = a12(mod, "t", torch.tensor([1.0, 0.3, 0.30002, -0.1]))
    s12 = 1.0 / 4095
    # 1228.5 levels is a tie -> 1229; 1228.58 -> 1229; the negative value clips to 0
    assert torch.allclose(y, torch.tensor([4095 * s12, 1229 * s12, 1229 * s12, 0.0]), atol=1e-7), y
    try:
        Q.ActQuant(bits=16)
        raise AssertionError("16 bits accepted")
    except ValueError:
        pass


def test_qat_weight_swap_restores_float_weights():
    torch.manual_seed(3)
    lin = torch.nn.Linear(3, 2)
    net = torch.nn.Module()
    net.fc = lin
    w0 = lin.weight.detach().clone()
    wq = Q.WeightQuant(net)
    xin = torch.tensor([[1.0, -2.0, 0.5]])
    with wq:
        assert torch.equal(lin.weight.detach(), Q.fake_quant_weight("fc.weight", w0))
        lin(xin).sum().backward()
    assert torch.equal(lin.weight.detach(), w0)
    assert torch.equal(lin.weight.grad, xin.expand(2, 3))  # d/dW of sum(W x + b) = x per row


def test_retarget_candidates_and_frame():
    """--retarget: only fully observed agents with a full future are candidates (and, with a minimum move, only the
    moving ones); a drawn scene has the candidate as its target, the old target as an agent, and its frame."""
    base = np.array([100.0, 50.0])
    tgt = [(*(base + [t - 19.0, 0.0]), t) for t in range(20)]
    tfut = [(*(base + [t - 19.0, 0.0]), t) for t in range(20, 50)]
    # a: moves 0.5 m per frame along +y (24.5 m from t=0 to t=49); b: parked; c: no future; d: frames 1..19 only
    a = [(*(base + [3.0, 0.5 * (t - 19)]), t) for t in range(20)]
    afut = [(*(base + [3.0, 0.5 * (t - 19)]), t) for t in range(20, 50)]
    b = [(*(base + [-4.0, 2.0]), t) for t in range(20)]
    bfut = [(*(base + [-4.0, 2.0]), t) for t in range(20, 50)]
    c = [(*(base + [6.0, 6.0]), t) for t in range(20)]
    d = [(*(base + [0.0, 8.0 + 0.1 * t]), t) for t in range(1, 20)]
    dfut = [(*(base + [0.0, 8.0 + 0.1 * t]), t) for t in range(20, 50)]
    s = make_scene([(0, tgt, tfut), (1, a, afut), (1, b, bfut), (1, c, []), (1, d, dfut)], 0)
    assert D.retarget_candidates(s).tolist() == [1, 2]
    assert D.retarget_candidates(s, min_move=5.0).tolist() == [1]
    assert D.retarget(s, np.random.default_rng(0), 0.0) is s
    r = D.retarget(s, np.random.default_rng(0), 1.0, min_move=5.0)
    assert r.kind.tolist() == [1, 0, 1, 1, 1] and s.kind.tolist() == [0, 1, 1, 1, 1]
    smp = D.make_sample(r)
    assert np.allclose(smp.inp.origin, base + [3.0, 0.0])
    # a heads +y in the world, so in its frame +x is world +y: its future is (0.5 k, 0) for k = 1..30
    assert_close(smp.gt[0], np.stack([0.5 * np.arange(1, 31), np.zeros(30)], -1), 1e-5, 1e-5)
    # the old target is an ordinary supervised agent now: moving +x in the world is -y in a's frame
    old = [k for k, ins in enumerate(smp.inp.agent_instance) if smp.inp.instance_source[ins] == 0]
    assert len(old) == 1 and smp.mask[old[0]] and not smp.is_target[old[0]]
    assert_close(smp.gt[old[0]], np.stack([np.zeros(30), -1.0 * np.arange(1, 31)], -1), 1e-5, 1e-5)
    # without candidates a drawn scene is unchanged
    s2 = make_scene([(0, tgt, tfut), (1, c, [])], 1)
    assert D.retarget(s2, np.random.default_rng(0), 1.0) is s2


def test_history_head_frames_and_scores():
    """Issue 19's candidate head (model.HEAD_OPTIONS): each agent's own frame and ordered history by hand, the
    agent-frame trajectory rotated back to the local frame, the score cross-entropy and the score ranking."""
    base = np.array([100.0, 50.0])
    tgt = [(*(base + [t - 19.0, 0.0]), t) for t in range(20)]
    tfut = [(*(base + [t - 19.0, 0.0]), t) for t in range(20, 50)]
    # agent a heads world +y at 0.25 m per frame, seen at frames 10..19 but 12 (a gap); agent b is parked
    a = [(*(base + [3.0, 0.25 * (t - 19)]), t) for t in range(10, 20) if t != 12]
    b = [(*(base + [-4.0, 2.0]), t) for t in range(5, 20)]
    s = make_scene([(0, tgt, tfut), (1, a, []), (1, b, [])], 0)
    inp = M.preprocess(s)
    # target: heading +x (the scene frame); slot t holds ((t - 19) / 10, 0, 1)
    assert_close(inp.head_rot[0], [1.0, 0.0], 1e-7, 1e-7)
    assert_close(inp.history[0, :, 0], (np.arange(20) - 19) / 10.0, 1e-6, 1e-6)
    assert np.all(inp.history[0, :, 1] == 0) and np.all(inp.history[0, :, 2] == 1)
    # a: anchor (3, 0); the first earlier point at >= 0.5 m is frame 17 (0.5 m back): heading local +y, (c, s) = (0, 1)
    assert_close(inp.head_rot[1], [0.0, 1.0], 1e-6, 1e-6)
    want = np.zeros((20, 3), np.float32)
    for t in [t for t in range(10, 20) if t != 12]:
        want[t] = (0.25 * (t - 19) / 10.0, 0.0, 1.0)  # behind the anchor along its own +x
    assert_close(inp.history[1], want, 1e-6, 1e-6)
    # b never moves 0.5 m: heading (1, 0), history slots 5..19 all (0, 0, 1)
    assert_close(inp.head_rot[2], [1.0, 0.0], 0, 0)
    assert np.all(inp.history[2, 5:, 2] == 1) and np.all(inp.history[2, :5] == 0)

    cfg = M.make_config(width=8, bottleneck=4, temporal=4, head=16, head_history=1, mode_scores=1)
    torch.manual_seed(0)
    net = M.TPCN(cfg).eval()
    assert net.head.fc1.weight.shape == (16, 8 + 60) and net.head.score.weight.shape == (6, 16)
    x = M.collate([inp])
    out = net.run(x)
    # the head's own output, rotated by hand: agent a's frame (c, s) = (0, 1) maps (tx, ty) to (-ty, tx)
    with torch.no_grad():
        f = x["features"]
        geo = net.geometry(x)
        for blk, g in zip(net.blocks, geo):
            _, f = blk(f, x, g)
        gm = M.scatter_mean(f, x["instance"], x["n_instances"])[x["agent_instance"]]
        raw, disp, score = net.head(gm, x["history"])
    assert_close(out["traj"][1, ..., 0].detach().numpy(), -raw[1, ..., 1].numpy(), 1e-6, 1e-6)
    assert_close(out["traj"][1, ..., 1].detach().numpy(), raw[1, ..., 0].numpy(), 1e-6, 1e-6)
    assert_close(out["traj"][0].detach().numpy(), raw[0].numpy(), 1e-6, 1e-6)
    # score loss: one agent, mode 2 is the best; the CE term is -log softmax(score)[2], added with its weight
    import train as TR

    tr = torch.zeros(1, 6, 30, 2)
    tr[0, 2] = 1.0
    gt = torch.ones(1, 30, 2)
    disp = torch.zeros(1, 6)
    sc = torch.tensor([[0.0, 1.0, 2.0, 0.5, -1.0, 0.0]])
    mask = torch.tensor([True])
    tg = torch.tensor([True])
    base_loss, _, _ = TR.loss_fn(tr, disp, gt, mask, tg, 4.0)
    with_sc, _, _ = TR.loss_fn(tr, disp, gt, mask, tg, 4.0, score=sc, score_weight=0.5)
    ce = -math.log(math.exp(2.0) / sum(math.exp(v) for v in [0.0, 1.0, 2.0, 0.5, -1.0, 0.0]))
    assert_close(float(with_sc - base_loss), 0.5 * ce, 1e-6, 1e-6)
    # ranking by score: descending, stable
    _, _, _, order = M.postprocess(np.zeros((1, 6, 30, 2)), np.zeros((1, 6)), inp_one(inp), sc.numpy())
    assert order[0].tolist() == [2, 1, 3, 0, 5, 4]


def test_history_head_export_round_trip_and_frame_slots():
    """The head options survive export -> load_weights (names, shapes, config version 2); frame slots hold each
    agent's own block-4 feature at its frame and nothing at frames it lacks; export refuses ``head_frames``."""
    rng = np.random.default_rng(3)
    inp = M.preprocess(random_scene(rng, n_agents=4, n_lanes=3))
    cfg = M.make_config(width=8, bottleneck=4, temporal=4, head=16, head_history=1, mode_scores=1, head_frames=3)
    torch.manual_seed(1)
    fnet = M.TPCN(cfg).eval()
    x = M.collate([inp])
    with torch.no_grad():
        f = x["features"]
        for blk, g in zip(fnet.blocks, fnet.geometry(x)):
            _, f = blk(f, x, g)
        slots, valid = M.frame_slots(f, x, 20)
    for a, ins in enumerate(x["agent_instance"].tolist()):
        pts = [i for i in range(len(f)) if int(x["instance"][i]) == ins]
        frames = {int(x["key_frame"][i]): i for i in pts}
        for t in range(20):
            if t in frames:
                assert valid[a, t] == 1 and torch.equal(slots[a, t], f[frames[t]])
            else:
                assert valid[a, t] == 0 and not slots[a, t].any()
    net = M.TPCN(M.make_config(width=8, bottleneck=4, temporal=4, head=16, head_history=1, mode_scores=1)).eval()
    with torch.no_grad():
        want = net.run(x)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "h.safetensors")
        try:
            E.export(fnet, path)
            raise AssertionError("export accepted head_frames")
        except ValueError as e:
            assert "head_frames is a reference-only experiment; the core does not run it" in str(e)
        assert not os.path.exists(path)
        E.export(net, path)
        back = M.load_weights(path)
        assert back.cfg == net.cfg and back.cfg["version"] == 2
        with torch.no_grad():
            got = back.run(x)
    for k in ("traj", "disp", "score"):
        assert torch.equal(got[k], want[k]), k


def test_config_versions_and_head_keys():
    """Config schema version 1 has no head keys; version 2 (``head_history`` / ``mode_scores``, 0 or 1) needs both;
    export writes version 2 exactly where a head option is on, else the version-1 JSON byte for byte."""
    import json

    def refused(cfg, words):
        try:
            M.check_config(cfg)
        except ValueError as e:
            assert words in str(e), str(e)
            return
        raise AssertionError(f"accepted {cfg}")

    v1 = M.make_config()
    assert v1["version"] == 1 and not any(k in v1 for k in M.HEAD_OPTIONS)
    assert M.make_config(head_history=0, mode_scores=0) == v1
    v2 = M.make_config(head_history=1)
    assert v2["version"] == 2 and v2["head_history"] == 1 and v2["mode_scores"] == 0
    assert list(v2) == M.CONFIG_KEYS + ["head_history", "mode_scores"]  # section 5 order: after crop
    assert M.make_config(mode_scores=1)["head_history"] == 0
    # version 2 with both off is a valid config (the same network as version 1)
    both0 = dict(v1, version=2, head_history=0, mode_scores=0)
    M.check_config(both0)
    # version 1 cannot carry the keys (on or off); version 2 needs both; values 0 or 1; versions 1 and 2 only
    refused(dict(v1, head_history=1), "version 1")
    refused(dict(v1, mode_scores=0), "version 1")
    refused(dict(v1, version=2, head_history=1), "lacks keys ['mode_scores']")
    refused(dict(v1, version=2), "lacks keys ['head_history', 'mode_scores']")
    refused(dict(v2, mode_scores=2), "mode_scores must be 0 or 1")
    refused(dict(v2, version=3), "version 3")
    try:
        M.make_config(version=1, head_history=1)
        raise AssertionError("make_config accepted version 1 with head_history")
    except ValueError:
        pass
    # legacy checkpoints (version 1 with only the keys that were on) are upgraded; exported files are not
    old = dict(v1, head_history=1, mode_scores=1)
    up = M.upgrade_config(old)
    assert up == M.make_config(head_history=1, mode_scores=1) and list(up) == list(v2)
    assert M.upgrade_config(v1) == v1 and M.upgrade_config(v2) == v2
    assert M.upgrade_config(dict(v1, mode_scores=1)) == M.make_config(mode_scores=1)
    # export's JSON: exactly the old version-1 text without head options (whatever the in-memory version) ...
    old_json = json.dumps({k: v1[k] for k in M.CONFIG_KEYS}, separators=(",", ":"))
    assert E.config_json(v1) == old_json and E.config_json(both0) == old_json
    # ... and version 2 with both keys after crop where one is on
    j = E.config_json(M.make_config(mode_scores=1))
    assert j == old_json.replace('"version":1', '"version":2')[:-1] + ',"head_history":0,"mode_scores":1}'
    assert json.loads(j) == M.make_config(mode_scores=1)
    # head_frames: reference only, a valid in-memory config but never exported
    hf = M.make_config(head_history=1, mode_scores=1, head_frames=4)
    M.check_config(hf)
    for fn in (E.config_json, E.check_exportable):
        try:
            fn(hf)
            raise AssertionError("head_frames accepted")
        except ValueError as e:
            assert "head_frames is a reference-only experiment; the core does not run it" in str(e)
    # a version-1 exported file that carries head keys is refused by load_weights (no upgrade of exported configs)
    import sfile

    net = M.TPCN(M.make_config(width=8, bottleneck=4, temporal=4, head=16, mode_scores=1))
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bad.safetensors")
        tensors = {k: v.detach().numpy() for k, v in net.state_dict().items()}
        sfile.write(path, tensors, {"tpcn.config": json.dumps(dict(M.upgrade_config(net.cfg), version=1))})
        try:
            M.load_weights(path)
            raise AssertionError("load_weights accepted a version-1 config with head keys")
        except ValueError as e:
            assert "version 1" in str(e)


def test_export_cli_on_a_train_head_checkpoint():
    """export.py's command line on a train_head.py-style checkpoint (legacy version-1 config with the head options):
    version-2 ``tpcn.config``, a train_head source note without machine paths, the checkpoint's outputs; a
    ``head_frames`` checkpoint is refused with the reference-only message."""
    import json

    from safetensors import safe_open

    old = dict(M.make_config(width=8, bottleneck=4, temporal=4, head=16), head_history=1, mode_scores=1)
    net = M.TPCN(M.upgrade_config(old)).eval()
    args = {"body": "models/b.safetensors", "data": "/somewhere/train.tpcnd", "head": 16, "epochs": 2, "seed": 1}
    x = M.collate([M.preprocess(random_scene(np.random.default_rng(8), n_agents=3, n_lanes=2))])
    with tempfile.TemporaryDirectory() as d:
        ck, out = os.path.join(d, "last.pt"), os.path.join(d, "h.safetensors")
        torch.save({"model": net.state_dict(), "config": old, "ablate": [], "state": {"step": 0, "epoch": 2},
                    "args": args}, ck)
        E.main([ck, out])
        with safe_open(out, "np") as f:
            meta = f.metadata()
        assert json.loads(meta["tpcn.config"]) == M.upgrade_config(old)
        src = meta["tpcn.source"]
        assert src.startswith("tools/reference/train_head.py checkpoint last.pt (body models/b.safetensors")
        assert "/somewhere" not in src and d not in src and "epoch 2" in src
        back = M.load_weights(out)
        with torch.no_grad():
            for k in ("traj", "disp", "score"):
                assert torch.equal(back.run(x)[k], net.run(x)[k]), k
        fcfg = dict(old, head_frames=2)
        torch.save({"model": M.TPCN(M.upgrade_config(fcfg)).state_dict(), "config": fcfg, "ablate": [],
                    "state": {}, "args": args}, ck)
        try:
            E.main([ck, os.path.join(d, "f.safetensors")])
            raise AssertionError("export accepted head_frames")
        except SystemExit as e:
            assert "head_frames is a reference-only experiment; the core does not run it" in str(e)
        assert not os.path.exists(os.path.join(d, "f.safetensors"))


def test_peers_split_is_the_forward():
    """bench.py --peers: peers.run_split (index work and dense sub-modules apart, both eager) is bit-identical to
    TPCN.run, for the pooled head and the history head, on one scene and on a batch."""
    import peers as PE

    rng = np.random.default_rng(23)
    for k, cfg in enumerate([small_cfg(), M.make_config(width=8, bottleneck=4, temporal=4, head=16, head_history=1,
                                                        mode_scores=1)]):
        torch.manual_seed(k)
        net = M.TPCN(cfg).eval()
        with torch.no_grad():  # non-zero biases (reset_parameters zeroes them)
            for prm in net.parameters():
                prm.add_(0.1 * torch.randn_like(prm))
        inps = [M.preprocess(random_scene(rng, spread=5.0, sid=j)) for j in range(2)]
        parts = PE.DenseParts(net)
        with torch.no_grad():
            for x in [M.collate(inps[:1]), M.collate(inps)]:
                ref = net(x)
                got = PE.run_split(net, parts, x)
                assert torch.equal(ref[0], got[0]) and torch.equal(ref[1], got[1]), k


def inp_one(inp):
    """``inp`` with only its first forecast agent (for postprocess checks on one row)."""
    from dataclasses import replace

    return replace(inp, anchor=inp.anchor[:1], agent_instance=inp.agent_instance[:1])


def test_train_head_mirrored_rows():
    """train_head.py --mirror: each scene reflected (y -> -y in the world) gives the same supervised agents with the
    ordered history and the local ground truth reflected exactly (y negated, the valid flags kept), while the pooled
    feature is the body's own on the reflected scene (a new input, not a transform of the old one)."""
    import train_head as TH

    with random_tpcnd(12, 30, 3) as (path, scenes):
        ds = D.Dataset(path)
        torch.manual_seed(0)
        body = M.TPCN(M.make_config(width=8, bottleneck=4, temporal=4, head=16)).eval()
        a, b = TH.head_rows(body, ds), TH.head_rows(body, ds, mirror=True)
    assert len(a["gt"]) == len(b["gt"]) > 0
    flip = torch.tensor([1.0, -1.0])
    assert torch.allclose(b["gt"], a["gt"] * flip, atol=1e-5)
    assert torch.allclose(b["hist"][..., :2], a["hist"][..., :2] * flip, atol=1e-6)
    assert torch.equal(b["hist"][..., 2], a["hist"][..., 2])
    assert torch.equal(b["is_target"], a["is_target"])
    assert not torch.allclose(b["g"], a["g"])
    sc = ds.scene(0)
    m = TH.mirrored(sc)
    assert np.array_equal(m.xy[:, 0], sc.xy[:, 0]) and np.array_equal(m.xy[:, 1], -sc.xy[:, 1])
    assert np.array_equal(m.future_xy[:, 1], -sc.future_xy[:, 1]) and np.array_equal(m.frame, sc.frame)


def test_stability_fake_quant_parts_and_input_rounding():
    """stability.py's attribution switches: ``--fake-quant head`` puts every head weight on its per-channel int8 grid
    and leaves the blocks' weights as they were (``body`` the other way round); ``--quantize-inputs 2,3:0.5``
    rounds exactly those feature columns to multiples of 0.5 and leaves the others."""
    import stability as S

    with random_tpcnd(13, 40, 2) as (path, scenes):
        for part in ("head", "body"):
            torch.manual_seed(0)
            net = M.TPCN(M.make_config(width=8, bottleneck=4, temporal=4, head=16))
            before = {k: v.clone() for k, v in net.state_dict().items()}
            try:
                S.fake_quantized(net, part, path, n=2)
            finally:
                M.ACT_HOOK = None
            for k, v in net.state_dict().items():
                in_part = k.startswith("head.") == (part == "head")
                if k.endswith(".weight") and in_part:
                    assert torch.equal(v, Q.fake_quant_weight(k, before[k])), k
                else:
                    assert torch.equal(v, before[k]), k
        ds = D.Dataset(path)
        plain = M.preprocess
        try:
            S.quantize_inputs("2,3:0.5")
            a, b = plain(ds.scene(0)), M.preprocess(ds.scene(0))
        finally:
            M.preprocess = plain
    assert np.array_equal(b.features[:, [0, 1, 4, 5, 6, 7]], a.features[:, [0, 1, 4, 5, 6, 7]])
    assert np.array_equal(b.features[:, 2:4], np.clip(np.round(a.features[:, 2:4] / 0.5), -127, 127) * 0.5)
    assert not np.array_equal(b.features[:, 2:4], a.features[:, 2:4])


def branch(vb, f, P):
    """``vb`` (a soft VoxelBranch) on features ``f`` at positions ``P`` (one scene, voxel size 0.5)."""
    inv, w, keys, e = M.voxelize_soft(P, torch.zeros(len(P), dtype=torch.long), 0.5)
    return vb(f, inv, keys, e, w)


def test_soft_voxels_bilinear_weights_and_continuity():
    # voxel size 0.5, centres at (i + 0.5) * 0.5: the point (0.3, 0.1) lies between the centres x 0.25 / 0.75 (t 0.1)
    # and y -0.25 / 0.25 (t 0.7): weights (1 - 0.1)(1 - 0.7), 0.1 (1 - 0.7), 0.9 * 0.7, 0.1 * 0.7
    P = torch.tensor([[0.3, 0.1], [0.9, 0.6]], dtype=torch.float32)
    inv, w, keys, e = M.voxelize_soft(P, torch.zeros(2, dtype=torch.long), 0.5)
    assert_close(w[0], [0.27, 0.03, 0.63, 0.07], 0, 1e-6)
    assert_close(w.sum(1), [1.0, 1.0], 0, 1e-6)
    # the corners of point 0 are voxels (0, -1), (1, -1), (0, 0), (1, 0); of point 1 (1, 0), (2, 0), (1, 1), (2, 1)
    assert len(keys) == 7 and int(inv[0, 3]) == int(inv[1, 0])
    # triangle embedding of u = q - floor(q): x 0.6 -> 1 - 2 |0.2| = 0.6, y 0.2 -> 1 - 2 |-0.6| = -0.2
    assert_close(e[0], [0.6, -0.2], 0, 1e-6)
    # the branch against a hand computation: occupancy of voxel (1, 0) is 0.07 + w[1, 0]
    torch.manual_seed(0)
    vb = M.VoxelBranch(3, 4, 2)
    f = torch.rand(2, 3)
    with torch.no_grad():
        out = vb(f, inv, keys, e, w)
    nv = len(keys)
    ws = torch.zeros(nv)
    fs = torch.zeros(nv, 3)
    for p in range(2):
        for c in range(4):
            ws[inv[p, c]] += w[p, c]
            fs[inv[p, c]] += w[p, c] * f[p]
    with torch.no_grad():
        v1 = torch.relu(vb.proj(fs / torch.clamp(ws, min=1)[:, None]))
        u = torch.relu(vb.down(v1)) * torch.clamp(ws, max=1)[:, None]
        v2 = torch.relu(v1 + vb.up(vb.conv(u, M.conv_neighbours(keys))))
        want = torch.relu(vb.to_point(torch.cat([(w[:, :, None] * v2[inv]).sum(1), e], 1)))
    assert_close(out, want, 1e-6, 1e-6)
    # continuity: moving a point across a voxel centre line and a voxel edge by 2 um changes the branch by little,
    # where the hard voxel branch jumps (its in-voxel embedding goes from +1 to -1 at the edge)
    for x in (0.25, 0.5):
        a = torch.tensor([[x - 1e-6, 0.1], [0.9, 0.6]])
        b = torch.tensor([[x + 1e-6, 0.1], [0.9, 0.6]])
        with torch.no_grad():
            assert float((branch(vb, f, a) - branch(vb, f, b)).abs().max()) < 1e-4, x
    hard = [M.voxelize(torch.tensor([[x, 0.1]]), torch.zeros(1, dtype=torch.long), 0.5)[2] for x in (0.5 - 1e-6,
                                                                                                      0.5 + 1e-6)]
    assert float(hard[0][0, 0] - hard[1][0, 0]) > 1.9
    # the option is reference-only: the config accepts it, export refuses it
    cfg = M.make_config(head_history=1, mode_scores=1, soft_voxels=1)
    assert cfg["soft_voxels"] == 1 and "soft_voxels" not in M.make_config()
    assert_raises(lambda: E.check_exportable(cfg), "soft_voxels")


def test_consistency_term():
    """train.py --consistency: zero between a batch and itself; between the batch and a moved copy the smooth L1
    (beta 0.1) mean change of traj, disp and scores over the scenes the noise leaves whole, computed here by hand."""
    import train as T
    from dataclasses import replace

    with random_tpcnd(12, 20, 3) as (path, scenes):
        ds = D.Dataset(path)
        torch.manual_seed(0)
        m = M.TPCN(M.make_config(width=8, bottleneck=4, temporal=4, head=16, head_history=1, mode_scores=1,
                                 soft_voxels=1)).eval()
        samples = [D.make_sample(ds.scene(i)) for i in range(3)]
        x, *_ = T.batch_tensors(samples, "cpu")
        with torch.no_grad():
            out = m.run(x)
            assert float(T.consistency_term(m, out, samples, samples, "cpu")) == 0.0
            rng = np.random.default_rng(0)  # a translation would change nothing: the network is invariant to it
            moved = [D.make_sample(replace(ds.scene(i), xy=ds.scene(i).xy + rng.uniform(-0.05, 0.05,
                                                                                          ds.scene(i).xy.shape)))
                     for i in range(3)]
            got = float(T.consistency_term(m, out, samples, moved, "cpu"))
            out2 = m.run(T.batch_tensors(moved, "cpu")[0])

        def sl1(a, b):
            e = np.abs(a.numpy().astype(np.float64) - b.numpy())
            return np.where(e < 0.1, 0.5 * e * e / 0.1, e - 0.05).mean()

        want = sum(sl1(out[k], out2[k]) for k in ("traj", "disp", "score"))
        assert got > 0 and abs(got - want) < 1e-5 * max(1.0, want), (got, want)
        # a scene whose agents differ is left out, and the later scenes' rows are matched in each batch
        def track(x0, vx, vy):
            return [(x0 + vx * t, vy * t, t) for t in range(20)], [(x0 + vx * t, vy * t, t) for t in range(20, 50)]

        two = make_scene([(0, *track(0.0, 0.5, 0.1)), (1, *track(3.0, 0.0, 0.2))])
        other = [D.make_sample(two)] + moved[1:]
        a0, b0 = len(samples[0].gt), len(other[0].gt)
        assert b0 == 2 and a0 != b0
        with torch.no_grad():
            got = float(T.consistency_term(m, out, samples, other, "cpu"))
            out3 = m.run(T.batch_tensors(other, "cpu")[0])
        want = sum(sl1(out[k][a0:], out3[k][b0:]) for k in ("traj", "disp", "score"))
        assert got > 0 and abs(got - want) < 1e-5 * max(1.0, want), (got, want)
        # a scene that loses a point is left out: with every scene changed, the term is 0
        cut = [replace(s, inp=replace(s.inp, features=s.inp.features[:-1])) for s in samples]
        with torch.no_grad():
            assert float(T.consistency_term(m, out, samples, cut, "cpu")) == 0.0


if __name__ == "__main__":
    torch.set_num_threads(1)
    tests = [v for k, v in list(globals().items()) if k.startswith("test_") and callable(v)]
    for t in tests:
        t()
        print(f"ok  {t.__name__}", flush=True)
    print(f"{len(tests)} tests passed")
