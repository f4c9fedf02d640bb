//! `tpcn-tools synth`: deterministic synthetic traffic scenes (docs/DATA.md, "Synthetic scenes").
//!
//! Scene `i` of seed `s` is a pure function of `(s, i)` ([`scene`]): a road network ([`network`]), a traffic
//! simulation on it ([`traffic`]) and an observation of it around a chosen target ([`observe`]). Scenes are generated
//! in parallel and collected in index order; all arithmetic is IEEE `+ - * / sqrt` and the `libm` crate, so the
//! file is byte-identical across runs, thread counts and platforms, and `N` scenes are a prefix of `N + M`.

pub mod geom;
pub mod network;
pub mod observe;
pub mod params;
pub mod rng;
pub mod traffic;

use rayon::prelude::*;

use crate::dataset::{Dataset, Kind, Scene};

/// Arguments of `tpcn-tools synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of scenes.
    #[arg(long)]
    pub scenes: usize,
    /// Random seed (same seed, same file).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output dataset file.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Scene `index` of `seed`. Fails (naming the scene) only if [`params::ATTEMPTS`] fresh networks in a row yield no
/// vehicle that can be the target, which the parameters make practically impossible.
pub fn scene(seed: u64, index: u64) -> Result<Scene, String> {
    let mut rng = rng::Rng::for_scene(seed, index);
    for _ in 0..params::ATTEMPTS {
        let net = network::generate(&mut rng);
        let traffic = traffic::simulate(&net, &mut rng);
        let name = format!("synth seed {seed} scene {index} {:?}", net.kind);
        if let Some(s) = observe::assemble(&net, &traffic, &mut rng, index as i64, name) {
            return Ok(s);
        }
    }
    Err(format!("synth: seed {seed} scene {index}: no target vehicle in {} attempts", params::ATTEMPTS))
}

/// Scenes `0..n` of `seed` (in parallel, in index order).
pub fn generate(seed: u64, n: usize) -> Result<Dataset, String> {
    generate_with_progress(seed, n, &indicatif::ProgressBar::hidden())
}

/// [`generate`], advancing `bar` by one per scene (from the rayon workers; the order of the steps is not the
/// index order, the result is).
pub fn generate_with_progress(seed: u64, n: usize, bar: &indicatif::ProgressBar) -> Result<Dataset, String> {
    let scenes = (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let s = scene(seed, i);
            bar.inc(1);
            s
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Dataset { scenes, source: format!("tpcn-tools synth --scenes {n} --seed {seed} (generator v1)") })
}

/// Counts for the summary line: instances and observed points by kind (target, agent, lane), future points.
pub fn counts(ds: &Dataset) -> ([usize; 3], [usize; 3], usize) {
    let (mut inst, mut pts, mut fut) = ([0; 3], [0; 3], 0);
    for inst_ in ds.scenes.iter().flat_map(|s| &s.instances) {
        let k = match inst_.kind {
            Kind::Target => 0,
            Kind::Agent => 1,
            Kind::Lane => 2,
        };
        inst[k] += 1;
        pts[k] += inst_.points.len();
        fut += inst_.future.len();
    }
    (inst, pts, fut)
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bar = crate::progress::bar(args.scenes as u64, "synth", "scenes", false);
    let ds = generate_with_progress(args.seed, args.scenes, &bar);
    bar.finish_and_clear();
    let ds = ds.map_err(anyhow::Error::msg)?;
    crate::dataset::write(&args.out, &ds)?;
    let (inst, pts, fut) = counts(&ds);
    println!(
        "synth: {} scenes, {} instances ({} targets, {} agents, {} lanes), {} points ({} agent, {} lane) + {} future \
         -> {}",
        ds.scenes.len(),
        inst.iter().sum::<usize>(),
        inst[0],
        inst[1],
        inst[2],
        pts.iter().sum::<usize>(),
        pts[0] + pts[1],
        pts[2],
        fut,
        args.out.display()
    );
    Ok(())
}
