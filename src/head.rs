//! MODEL.md 3.4: per forecast agent the mean of `F_4`, its own frame and history (`head_history`), the MLP, the
//! mode probabilities (`mode_scores`), mode ranking, anchors and world coordinates.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::Model;
use crate::config::{Config, HISTORY_INPUTS, HORIZON, MAX_MODES};
use crate::error::{Error, Resource};
use crate::kernels::{linear, Kernel, Layer};
use crate::observer::{Observer, Tap};
use crate::output::AgentForecast;
use crate::preprocess::{Frame, Instance};
use crate::scatter::run_mean;
use crate::scene::Kind;

/// Mode order by `disp` ascending, ties keeping the lower mode index (stable insertion sort, `total_cmp`).
pub fn rank_modes(disp: &[f32], order: &mut [u8]) {
    let k = disp.len().min(order.len());
    for (m, o) in order.iter_mut().enumerate().take(k) {
        *o = m as u8;
    }
    let order = order.get_mut(..k).unwrap_or(&mut []);
    let d = |m: u8| disp.get(m as usize).copied().unwrap_or(0.0);
    for a in 1..order.len() {
        let mut b = a;
        while b > 0 {
            let Some([x, y]) = order.get_mut(b - 1..=b) else { break };
            if d(*y).total_cmp(&d(*x)).is_lt() {
                core::mem::swap(x, y);
                b -= 1;
            } else {
                break;
            }
        }
    }
}

/// The forecast agents in output order: the target, then the other agents in canonical order.
/// Yields (surviving instance index, instance).
pub fn agents(inst: &[Instance]) -> impl Iterator<Item = (usize, &Instance)> {
    let target = inst.iter().enumerate().filter(|i| i.1.kind == Kind::Target);
    target.chain(inst.iter().enumerate().filter(|i| i.1.kind == Kind::Agent))
}

/// Scale of the history input, m (MODEL.md 3.4).
pub const HISTORY_SCALE: f32 = 10.0;
/// An agent's heading comes from the first earlier point at least this far from its anchor, m (MODEL.md 3.4).
pub const HEADING_MIN: f32 = 0.5;

/// One forecast agent's own frame and history input (MODEL.md 3.4, `head_history`): the rotation `(c, s)` of its
/// heading in the scene's local frame and the `3 * history` values `x_h`, `[f][3]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentFrame {
    /// `(c, s)`: the agent's heading in the local frame (`(1, 0)` when no point is far enough).
    pub rot: [f32; 2],
    /// `x_h`: per observed frame `f`, the point's offset from the anchor in the agent's frame / [`HISTORY_SCALE`]
    /// and 1; `(0, 0, 0)` for a frame without a point.
    pub hist: [f32; HISTORY_INPUTS],
}

impl AgentFrame {
    /// The frame of an instance from its surviving points `pos` (local positions, canonical order; the last is
    /// the anchor) and their frames `kt` (MODEL.md 3.4; f32, the reference's order of operations).
    pub fn of(pos: &[[f32; 2]], kt: &[u8]) -> AgentFrame {
        let a = pos.last().copied().unwrap_or([0.0; 2]);
        let mut rot = [1.0f32, 0.0];
        for q in pos.iter().rev().skip(1) {
            let h = [a[0] - q[0], a[1] - q[1]];
            let n = libm::sqrtf(h[0] * h[0] + h[1] * h[1]);
            if n >= HEADING_MIN {
                rot = [h[0] / n, h[1] / n];
                break;
            }
        }
        let [c, s] = rot;
        let mut hist = [0.0; HISTORY_INPUTS];
        for (p, &f) in pos.iter().zip(kt) {
            let d = [p[0] - a[0], p[1] - a[1]];
            let at = 3 * f as usize;
            if let Some([x, y, v]) = hist.get_mut(at..at + 3) {
                *x = (c * d[0] + s * d[1]) / HISTORY_SCALE;
                *y = (-s * d[0] + c * d[1]) / HISTORY_SCALE;
                *v = 1.0;
            }
        }
        AgentFrame { rot, hist }
    }

    /// An offset `t` in the agent's frame, in the local frame: `(c*tx - s*ty, s*tx + c*ty)`.
    #[inline]
    pub fn rotate_to_local(&self, t: [f32; 2]) -> [f32; 2] {
        let [c, s] = self.rot;
        [c * t[0] - s * t[1], s * t[0] + c * t[1]]
    }
}

/// The mode probabilities: `softmax(score)` over the first `k` (MODEL.md 3.4), max-subtracted.
pub fn softmax(score: &[f32], prob: &mut [f32]) {
    let m = score.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for (p, &z) in prob.iter_mut().zip(score) {
        *p = libm::expf(z - m);
        sum += *p;
    }
    for p in prob.iter_mut().take(score.len()) {
        *p /= sum;
    }
}

/// Where the head's results go: the points' local positions and frames (for the anchors and the agents' own
/// frames), the surviving instances, the scene's frame and the forecast slots.
pub struct Agents<'a, 'o> {
    /// Local position of each point.
    pub pos: &'a [[f32; 2]],
    /// Key frame of each point.
    pub kt: &'a [u8],
    /// Surviving instances.
    pub inst: &'a [Instance],
    /// The scene's local frame.
    pub frame: &'a Frame,
    /// One slot per forecast agent.
    pub out: &'o mut [AgentForecast],
}

impl Agents<'_, '_> {
    /// The number of forecast agents, or the capacity error if they do not fit `out`.
    pub fn count(&self) -> Result<usize, Error> {
        let count = agents(self.inst).count();
        if count > self.out.len() {
            return Err(Error::Capacity { resource: Resource::Agents, capacity: self.out.len(), needed: count });
        }
        Ok(count)
    }
}

/// What [`finish`] reads besides the head's outputs.
struct View<'a> {
    pos: &'a [[f32; 2]],
    frame: &'a Frame,
    scores: bool,
}

/// The head's raw outputs for one agent: `disp`, the score logits and the trajectories in head mode order, `k`
/// modes used.
pub(crate) struct Modes {
    /// Modes used.
    pub k: usize,
    /// Expected endpoint error of each mode.
    pub disp: [f32; MAX_MODES],
    /// Score logit of each mode (`mode_scores`; otherwise unused).
    pub score: [f32; MAX_MODES],
    /// Trajectory offsets of each mode (the agent's frame with `head_history`, else the local frame).
    pub raw: [[[f32; 2]; HORIZON]; MAX_MODES],
}

impl Modes {
    /// `k` modes, all zeros.
    pub fn new(k: usize) -> Self {
        Modes {
            k: k.min(MAX_MODES),
            disp: [0.0; MAX_MODES],
            score: [0.0; MAX_MODES],
            raw: [[[0.0; 2]; HORIZON]; MAX_MODES],
        }
    }
}

/// Fills one agent's forecast from the head's raw outputs: the probabilities (`mode_scores`), ranks the modes,
/// rotates them out of the agent's frame (`af`, `head_history`), anchors them at the instance's last point and
/// converts them to world coordinates. `q` is the instance's index among the surviving ones.
fn finish(fc: &mut AgentForecast, q: usize, ins: &Instance, m: &Modes, af: Option<&AgentFrame>, ag: &View<'_>) {
    let k = m.k;
    let mut order = [0u8; MAX_MODES];
    rank_modes(m.disp.get(..k).unwrap_or(&[]), &mut order);
    let mut prob = [0.0f32; MAX_MODES];
    if ag.scores {
        softmax(m.score.get(..k).unwrap_or(&[]), &mut prob);
    }
    let anchor = ag.pos.get(ins.range().end.wrapping_sub(1)).copied().unwrap_or([0.0; 2]);
    fc.track = ins.track;
    fc.instance = ins.source;
    fc.index = q as u32;
    fc.anchor = anchor;
    fc.modes = k;
    fc.order = order;
    fc.prob = [0.0; MAX_MODES];
    for (r, &o) in order.iter().enumerate().take(k) {
        let src = m.raw.get(o as usize).copied().unwrap_or([[0.0; 2]; HORIZON]);
        if let (Some(d), Some(p), Some(loc), Some(wor)) =
            (fc.disp.get_mut(r), fc.prob.get_mut(r), fc.local.get_mut(r), fc.world.get_mut(r))
        {
            *d = m.disp.get(o as usize).copied().unwrap_or(0.0);
            *p = prob.get(o as usize).copied().unwrap_or(0.0);
            for ((l, w), s) in loc.iter_mut().zip(wor.iter_mut()).zip(src.iter()) {
                let off = af.map_or(*s, |af| af.rotate_to_local(*s));
                *l = [anchor[0] + off[0], anchor[1] + off[1]];
                *w = ag.frame.to_world(*l);
            }
        }
    }
}

/// The rows of `traj` that produce mode `m`'s trajectory (`2 T` outputs).
pub(crate) fn traj_mode<'a>(traj: &Layer<'a>, m: usize) -> Layer<'a> {
    let rows = HORIZON * 2;
    Layer {
        weight: traj.weight.row_block(m * rows, rows),
        bias: traj.bias.slice(m * rows, rows),
        q: traj.q.slice(m * rows, rows),
    }
}

/// For each forecast agent (`a`-th, instance `ins`) computes its own frame (`head_history`) and runs
/// `mlp(a, ins, x_h, modes)` (`x_h` the history input, empty without `head_history`), which fills the head's raw
/// outputs (`modes.k` modes of the model's `modes`), then ranks and anchors them into the agent's slot; returns
/// the number of forecast agents.
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub(crate) fn each_agent(
    ag: Agents<'_, '_>,
    cfg: &Config,
    mut mlp: impl FnMut(usize, &Instance, &[f32], &mut Modes),
) -> Result<usize, Error> {
    each_agent_batch::<1>(ag, cfg, |slots, modes| {
        for (sl, m) in slots.iter().zip(modes.iter_mut()) {
            mlp(sl.a, sl.ins, sl.hist, m);
        }
    })
}

/// One forecast agent of a batch ([`each_agent_batch`]).
pub(crate) struct Slot<'a> {
    /// Its index among the forecast agents.
    pub a: usize,
    /// Its instance.
    pub ins: &'a Instance,
    /// Its history input `x_h` (empty without `head_history`).
    pub hist: &'a [f32],
}

/// An agent of [`each_agent_batch`]'s batch: its index, (surviving instance index, instance) and forecast slot.
type Pending<'i, 'o> = (usize, (usize, &'i Instance), &'o mut AgentForecast);

/// [`each_agent`] for up to `B` agents at a time, in the same order: `mlp(slots, modes)` fills the raw outputs
/// `modes[i]` of the agents `slots[i]` (1 to `B` of them), then each is ranked and anchored into its slot.
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub(crate) fn each_agent_batch<const B: usize>(
    ag: Agents<'_, '_>,
    cfg: &Config,
    mut mlp: impl FnMut(&[Slot<'_>], &mut [Modes]),
) -> Result<usize, Error> {
    let count = ag.count()?;
    let Agents { pos, kt, inst, frame, out } = ag;
    let view = View { pos, frame, scores: cfg.mode_scores };
    let mut todo = agents(inst).zip(out.iter_mut()).enumerate().peekable();
    while todo.peek().is_some() {
        let mut batch: [Option<Pending<'_, '_>>; B] = core::array::from_fn(|_| None);
        let mut frames: [Option<AgentFrame>; B] = [None; B];
        let mut n = 0;
        for (d, f) in batch.iter_mut().zip(frames.iter_mut()) {
            let Some((a, ((q, ins), fc))) = todo.next() else { break };
            *f = cfg.head_history.then(|| {
                let r = ins.range();
                AgentFrame::of(pos.get(r.clone()).unwrap_or(&[]), kt.get(r).unwrap_or(&[]))
            });
            *d = Some((a, (q, ins), fc));
            n += 1;
        }
        let mut modes: [Modes; B] = core::array::from_fn(|_| Modes::new(cfg.modes));
        {
            let list: [Slot<'_>; B] = core::array::from_fn(|i| match (batch.get(i), frames.get(i)) {
                (Some(Some((a, (_, ins), _))), Some(f)) => {
                    Slot { a: *a, ins, hist: f.as_ref().map_or(&[][..], |f| &f.hist[..]) }
                }
                _ => Slot { a: 0, ins: &Instance::EMPTY, hist: &[] },
            });
            mlp(list.get(..n).unwrap_or(&[]), modes.get_mut(..n).unwrap_or(&mut []));
        }
        for ((d, f), m) in batch.iter_mut().zip(&frames).zip(&modes).take(n) {
            if let Some((_, (q, ins), fc)) = d {
                finish(fc, *q, ins, m, f.as_ref(), &view);
            }
        }
    }
    Ok(count)
}

/// Runs the head (f32) on `F_4` in `feat`; fills `ag.out` and returns the number of forecast agents. `tmp` and
/// `hid` are scratch rows.
pub(crate) fn run<K: Kernel, O: Observer, const W: usize, const H: usize>(
    kernel: &K,
    model: &Model<'_>,
    feat: &[[f32; W]],
    ag: Agents<'_, '_>,
    tmp: &mut [[f32; W]; 4],
    hid: &mut [[f32; H]; 2],
    obs: &mut O,
) -> Result<usize, Error> {
    let (cfg, hw) = (model.config(), &model.head);
    let (c, h) = (cfg.width, cfg.head);
    let [g, _, _, _] = tmp;
    let [h1, h2] = hid;
    each_agent(ag, cfg, |a, ins, hist, modes| {
        let g = g.get_mut(..c).unwrap_or(&mut []);
        run_mean(feat.get(ins.range()).unwrap_or(&[]), 0, c, g);
        obs.row(Tap::HeadMean, a, g);
        if !hist.is_empty() {
            obs.row(Tap::HeadHistory, a, hist);
        }
        let h1 = h1.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc1, &[g, hist], h1, true);
        obs.row(Tap::HeadHidden1, a, h1);
        let h2 = h2.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc2, &[h1], h2, true);
        obs.row(Tap::HeadHidden2, a, h2);
        let k = modes.k;
        let dm = modes.disp.get_mut(..k).unwrap_or(&mut []);
        linear(kernel, &hw.disp, &[h2], dm, false);
        obs.row(Tap::HeadDisp, a, dm);
        if cfg.mode_scores {
            let sc = modes.score.get_mut(..k).unwrap_or(&mut []);
            linear(kernel, &hw.score, &[h2], sc, false);
            obs.row(Tap::HeadScore, a, sc);
        }
        for (m, r) in modes.raw.iter_mut().enumerate().take(k) {
            let flat = r.as_flattened_mut();
            linear(kernel, &traj_mode(&hw.traj, m), &[h2], flat, false);
            obs.row(Tap::HeadTraj, a * k + m, flat);
        }
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn stable_ranking() {
        let mut o = [9u8; 6];
        rank_modes(&[0.5, -0.1, 0.5, 0.2, -0.1, 3.0], &mut o);
        assert_eq!(o, [1, 4, 3, 0, 2, 5]);
        let mut o = [9u8; 3];
        rank_modes(&[1.0, 1.0, 1.0], &mut o);
        assert_eq!(o, [0, 1, 2]);
    }
}
