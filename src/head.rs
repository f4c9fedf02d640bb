//! MODEL.md 3.4: per forecast agent the mean of `F_4`, the MLP, mode ranking, anchors and world coordinates.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::HeadWeights;
use crate::config::{Config, HORIZON, MAX_MODES};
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

/// Fills one agent's forecast from the head's raw outputs (`disp` and `raw` trajectories in head mode order, `k`
/// used): ranks the modes, anchors them at the instance's last point and converts them to world coordinates.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    fc: &mut AgentForecast,
    q: usize,
    ins: &Instance,
    k: usize,
    pos: &[[f32; 2]],
    disp: &[f32; MAX_MODES],
    raw: &[[[f32; 2]; HORIZON]; MAX_MODES],
    frame: &Frame,
) {
    let mut order = [0u8; MAX_MODES];
    rank_modes(disp.get(..k).unwrap_or(&[]), &mut order);
    let anchor = pos.get(ins.range().end.wrapping_sub(1)).copied().unwrap_or([0.0; 2]);
    fc.track = ins.track;
    fc.instance = ins.source;
    fc.index = q as u32;
    fc.anchor = anchor;
    fc.modes = k;
    fc.order = order;
    for (r, &m) in order.iter().enumerate().take(k) {
        let src = raw.get(m as usize).copied().unwrap_or([[0.0; 2]; HORIZON]);
        if let (Some(d), Some(loc), Some(wor)) = (fc.disp.get_mut(r), fc.local.get_mut(r), fc.world.get_mut(r)) {
            *d = disp.get(m as usize).copied().unwrap_or(0.0);
            for ((l, w), s) in loc.iter_mut().zip(wor.iter_mut()).zip(src.iter()) {
                *l = [anchor[0] + s[0], anchor[1] + s[1]];
                *w = frame.to_world(*l);
            }
        }
    }
}

/// Runs the head; fills `out` and returns the number of forecast agents.
#[allow(clippy::too_many_arguments)]
pub fn run<K: Kernel, O: Observer, const W: usize, const H: usize>(
    kernel: &K,
    hw: &HeadWeights<'_>,
    cfg: &Config,
    feat: &[[f32; W]],
    pos: &[[f32; 2]],
    inst: &[Instance],
    frame: &Frame,
    out: &mut [AgentForecast],
    tmp: &mut [[f32; W]; 4],
    hid: &mut [[f32; H]; 2],
    obs: &mut O,
) -> Result<usize, Error> {
    let (c, h, k) = (cfg.width, cfg.head, cfg.modes.min(MAX_MODES));
    let count = agents(inst).count();
    if count > out.len() {
        return Err(Error::Capacity { resource: Resource::Agents, capacity: out.len(), needed: count });
    }
    let [g, _, _, _] = tmp;
    let [h1, h2] = hid;
    for (a, ((q, ins), fc)) in agents(inst).zip(out.iter_mut()).enumerate() {
        let g = g.get_mut(..c).unwrap_or(&mut []);
        run_mean(feat.get(ins.range()).unwrap_or(&[]), 0, c, g);
        obs.row(Tap::HeadMean, a, g);
        let h1 = h1.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc1, &[g], h1, true);
        obs.row(Tap::HeadHidden1, a, h1);
        let h2 = h2.get_mut(..h).unwrap_or(&mut []);
        linear(kernel, &hw.fc2, &[h1], h2, true);
        obs.row(Tap::HeadHidden2, a, h2);
        let mut disp = [0.0f32; MAX_MODES];
        let dm = disp.get_mut(..k).unwrap_or(&mut []);
        linear(kernel, &hw.disp, &[h2], dm, false);
        obs.row(Tap::HeadDisp, a, dm);
        let mut raw = [[[0.0f32; 2]; HORIZON]; MAX_MODES];
        for (m, r) in raw.iter_mut().enumerate().take(k) {
            let rows = HORIZON * 2;
            let layer = Layer {
                weight: hw.traj.weight.row_block(m * rows, rows),
                bias: hw.traj.bias.slice(m * rows, rows),
                q: hw.traj.q.slice(m * rows, rows),
            };
            let flat = r.as_flattened_mut();
            linear(kernel, &layer, &[h2], flat, false);
            obs.row(Tap::HeadTraj, a * k + m, flat);
        }
        finish(fc, q, ins, k, pos, &disp, &raw, frame);
    }
    Ok(count)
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
