//! MODEL.md 3.4: per forecast agent the mean of `F_4`, the MLP, mode ranking, anchors and world coordinates.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::Model;
use crate::config::{HORIZON, MAX_MODES};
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

/// Where the head's results go: the points' local positions (for the anchors), the surviving instances, the
/// scene's frame and the forecast slots.
pub struct Agents<'a, 'o> {
    /// Local position of each point.
    pub pos: &'a [[f32; 2]],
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

/// The head's raw outputs for one agent: `disp` and the trajectories in head mode order, `k` modes used.
pub(crate) struct Modes {
    /// Modes used.
    pub k: usize,
    /// Expected endpoint error of each mode.
    pub disp: [f32; MAX_MODES],
    /// Trajectory offsets of each mode.
    pub raw: [[[f32; 2]; HORIZON]; MAX_MODES],
}

impl Modes {
    /// `k` modes, all zeros.
    pub fn new(k: usize) -> Self {
        Modes { k: k.min(MAX_MODES), disp: [0.0; MAX_MODES], raw: [[[0.0; 2]; HORIZON]; MAX_MODES] }
    }
}

/// Fills one agent's forecast from the head's raw outputs: ranks the modes, anchors them at the instance's last
/// point and converts them to world coordinates. `q` is the instance's index among the surviving ones.
fn finish(fc: &mut AgentForecast, q: usize, ins: &Instance, m: &Modes, pos: &[[f32; 2]], frame: &Frame) {
    let k = m.k;
    let mut order = [0u8; MAX_MODES];
    rank_modes(m.disp.get(..k).unwrap_or(&[]), &mut order);
    let anchor = pos.get(ins.range().end.wrapping_sub(1)).copied().unwrap_or([0.0; 2]);
    fc.track = ins.track;
    fc.instance = ins.source;
    fc.index = q as u32;
    fc.anchor = anchor;
    fc.modes = k;
    fc.order = order;
    for (r, &o) in order.iter().enumerate().take(k) {
        let src = m.raw.get(o as usize).copied().unwrap_or([[0.0; 2]; HORIZON]);
        if let (Some(d), Some(loc), Some(wor)) = (fc.disp.get_mut(r), fc.local.get_mut(r), fc.world.get_mut(r)) {
            *d = m.disp.get(o as usize).copied().unwrap_or(0.0);
            for ((l, w), s) in loc.iter_mut().zip(wor.iter_mut()).zip(src.iter()) {
                *l = [anchor[0] + s[0], anchor[1] + s[1]];
                *w = frame.to_world(*l);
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

/// For each forecast agent (`a`-th, instance `ins`) runs `mlp(a, ins, modes)`, which fills the head's raw outputs
/// (`modes.k` modes of the model's `modes`), then ranks and anchors them into the agent's slot; returns the number
/// of forecast agents.
pub(crate) fn each_agent(
    ag: Agents<'_, '_>,
    modes: usize,
    mut mlp: impl FnMut(usize, &Instance, &mut Modes),
) -> Result<usize, Error> {
    let count = ag.count()?;
    for (a, ((q, ins), fc)) in agents(ag.inst).zip(ag.out.iter_mut()).enumerate() {
        let mut m = Modes::new(modes);
        mlp(a, ins, &mut m);
        finish(fc, q, ins, &m, ag.pos, ag.frame);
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
    each_agent(ag, cfg.modes, |a, ins, modes| {
        let g = g.get_mut(..c).unwrap_or(&mut []);
        run_mean(feat.get(ins.range()).unwrap_or(&[]), 0, c, g);
        obs.row(Tap::HeadMean, a, g);
        let h1 = h1.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc1, &[g], h1, true);
        obs.row(Tap::HeadHidden1, a, h1);
        let h2 = h2.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc2, &[h1], h2, true);
        obs.row(Tap::HeadHidden2, a, h2);
        let k = modes.k;
        let dm = modes.disp.get_mut(..k).unwrap_or(&mut []);
        linear(kernel, &hw.disp, &[h2], dm, false);
        obs.row(Tap::HeadDisp, a, dm);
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
