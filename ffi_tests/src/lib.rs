//! Helpers of the C ABI tests (`tests/c_api.rs`): build the static library, make the model blob, write the flat
//! scene dump the C programs read, compute the Rust API's output in the same text format, compile and run the
//! C/C++ programs.
//!
//! Environment (used by `.ci/run`): `TPCN_FFI_CFLAGS` adds compiler and linker flags (sanitizers),
//! `TPCN_FFI_RUNNER` prefixes every run of a compiled program (valgrind), `TPCN_FFI_SCENES` caps the number of
//! fixture scenes (valgrind is slow).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use tpcn::blob::Precision;
use tpcn::{Engine, Int8Engine, Kind, Model, Point, Scene};
use tpcn_tools::dataset;

/// Where the model of the tests comes from.
pub enum ModelSource {
    /// Safetensors weights under the repository, converted to an f32 blob at test time.
    Convert(&'static str),
    /// A committed blob under the repository, used as is.
    Blob(&'static str),
}

/// The model every C/C++ test runs: the shipped int8 model, as committed. The tests compare the C output with
/// the Rust API's output computed at test time, never with stored numbers, so new weights need no change here.
pub const MODEL: ModelSource = ModelSource::Blob("models/default.tpcn");

/// A float model for the faults only a float blob can have (a NaN weight: `TPCN_STATUS_MODEL_TENSOR_NON_FINITE`),
/// written as `f32.tpcn` next to the capacity blobs.
pub const FLOAT_MODEL: ModelSource = ModelSource::Convert("models/synthetic.safetensors");

/// The fixture datasets whose scenes the programs predict, in order.
pub const FIXTURES: [&str; 3] = [
    "tests/fixtures/av1_val.tpcnd",
    "tests/fixtures/av2_0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca.tpcnd",
    "tests/fixtures/synth_small.tpcnd",
];

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().unwrap_or_else(|_| PathBuf::from(".."))
}

/// The folder the tests write to (`target/ffi_tests/<name>`), created empty.
pub fn work_dir(name: &str) -> PathBuf {
    let dir = root().join("target/ffi_tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir
}

/// Runs a command, panicking with its output on failure; returns stdout.
pub fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        panic!(
            "{cmd:?} failed ({}):\n--- stdout\n{text}\n--- stderr\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    text
}

/// Builds `target/release/libtpcn.a` exactly as docs/C_API.md says (`cargo rustc --release -p tpcn --crate-type
/// staticlib`, as the CMake package does) and returns its folder. Once per test process.
pub fn staticlib_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = root();
        let target = root.join("target");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        run(Command::new(cargo)
            .current_dir(&root)
            .args(["rustc", "--release", "-p", "tpcn", "--lib", "--crate-type", "staticlib", "--target-dir"])
            .arg(&target)
            // the outer `cargo test` may set flags for its own profile; this build is the documented one
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS"));
        let dir = target.join("release");
        assert!(dir.join("libtpcn.a").is_file(), "no libtpcn.a in {}", dir.display());
        dir
    })
}

/// The model blob bytes of [`MODEL`].
pub fn model_blob() -> Vec<u8> {
    blob_of(&MODEL)
}

/// The blob bytes of `source`.
pub fn blob_of(source: &ModelSource) -> Vec<u8> {
    let root = root();
    match *source {
        ModelSource::Convert(p) => {
            let w = std::fs::read(root.join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
            tpcn_tools::convert::convert_bytes(&w, Precision::F32).unwrap_or_else(|e| panic!("{p}: {e:#}"))
        }
        ModelSource::Blob(p) => std::fs::read(root.join(p)).unwrap_or_else(|e| panic!("{p}: {e}")),
    }
}

/// Blobs whose models exceed one engine capacity each, by file name: `width.tpcn` (C = 80 > 64), `nsample.tpcn`
/// (40 > 32), `head.tpcn` (H = 600 > 512): `TPCN_STATUS_CAPACITY_WIDTH`, `_NSAMPLE`, `_HEAD_WIDTH` at init;
/// `f32.tpcn`, the valid [`FLOAT_MODEL`]; and `scores.tpcn`, the valid [`scores_blob`] (mode probabilities
/// whatever [`MODEL`] is).
pub fn capacity_blobs() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = over_capacity_blobs();
    out.push(("f32.tpcn", blob_of(&FLOAT_MODEL)));
    out.push(("scores.tpcn", scores_blob()));
    out
}

/// A float model with mode scores (and the head's history input) from random weights, default sizes: its
/// forecasts have probabilities that sum to 1.
pub fn scores_blob() -> Vec<u8> {
    let cfg = tpcn::Config { version: 2, mode_scores: true, head_history: true, ..tpcn::Config::default() };
    let w = tpcn_tools::convert::random_weights(&cfg, 5);
    tpcn_tools::convert::to_blob(&cfg, &w, Precision::F32).unwrap_or_else(|e| panic!("scores.tpcn: {e:#}"))
}

fn over_capacity_blobs() -> Vec<(&'static str, Vec<u8>)> {
    let d = tpcn::Config::default();
    let cfgs = [
        ("width.tpcn", tpcn::Config { width: 80, ..d }),
        ("nsample.tpcn", tpcn::Config { nsample: 40, ..d }),
        ("head.tpcn", tpcn::Config { head: 600, ..d }),
    ];
    cfgs.iter()
        .map(|(name, cfg)| {
            let w = tpcn_tools::convert::random_weights(cfg, 3);
            (*name, tpcn_tools::convert::to_blob(cfg, &w, Precision::F32).unwrap_or_else(|e| panic!("{name}: {e:#}")))
        })
        .collect()
}

/// A C header embedding `bytes` as `static const unsigned char <name>[]` and `<name>_len` (what `xxd -i` writes).
pub fn embed_header(name: &str, bytes: &[u8]) -> String {
    let mut s =
        format!("/* generated by ffi_tests: {} bytes */\nstatic const unsigned char {name}[] = {{\n", bytes.len());
    for chunk in bytes.chunks(16) {
        s.push_str("   ");
        for b in chunk {
            let _ = write!(s, " 0x{b:02x},");
        }
        s.push('\n');
    }
    let _ = write!(s, "}};\nstatic const unsigned long {name}_len = {}UL;\n", bytes.len());
    s
}

/// One scene as the programs see it: instances of (kind, track, points) in the fixture's order.
pub struct FlatScene {
    /// Source scene id.
    pub id: i64,
    /// Instances.
    pub instances: Vec<(Kind, i64, Vec<Point>)>,
}

/// The observed part of every scene of [`FIXTURES`] (at most `TPCN_FFI_SCENES` scenes if set).
pub fn fixture_scenes() -> Vec<FlatScene> {
    let cap: usize = std::env::var("TPCN_FFI_SCENES").ok().and_then(|v| v.parse().ok()).unwrap_or(usize::MAX);
    let mut out = Vec::new();
    for f in FIXTURES {
        let ds = dataset::read(&root().join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        for s in ds.scenes {
            let instances = s
                .instances
                .iter()
                .map(|i| {
                    let kind = match i.kind {
                        dataset::Kind::Target => Kind::Target,
                        dataset::Kind::Agent => Kind::Agent,
                        dataset::Kind::Lane => Kind::Lane,
                    };
                    (kind, i.track, i.points.iter().map(|p| Point::new(p.x, p.y, p.frame)).collect())
                })
                .collect();
            out.push(FlatScene { id: s.id, instances });
        }
    }
    out.truncate(cap.max(1));
    out
}

/// The flat text dump the C programs read (`ffi_tests/c/common.h`): `scenes N`, then per scene `scene ID M`, per
/// instance `inst KIND TRACK N`, per point `XBITS YBITS FRAME` (IEEE bits of the doubles in hex: exact).
pub fn scene_dump(scenes: &[FlatScene]) -> String {
    let mut s = format!("scenes {}\n", scenes.len());
    for sc in scenes {
        let _ = writeln!(s, "scene {} {}", sc.id, sc.instances.len());
        for (k, track, pts) in &sc.instances {
            let _ = writeln!(s, "inst {} {track} {}", *k as u8, pts.len());
            for p in pts {
                let _ = writeln!(s, "{:016x} {:016x} {}", p.x.to_bits(), p.y.to_bits(), p.frame);
            }
        }
    }
    s
}

/// What the Rust API predicts for `scenes`, in the text format the C and C++ tests print (`print_agent` in
/// `ffi_tests/c/common.h`): per scene a `scene` line with the counters, per agent an `agent` line with every
/// displacement, probability and world coordinate as IEEE bits.
pub fn expected_output(model: &[u8], scenes: &[FlatScene]) -> String {
    expected_output_of(model, &scenes.iter().collect::<Vec<_>>())
}

/// As [`expected_output`], for scenes in any order.
pub fn expected_output_of(model: &[u8], scenes: &[&FlatScene]) -> String {
    static ENGINE: std::sync::Mutex<Engine> = std::sync::Mutex::new(Engine::new());
    static INT8: std::sync::Mutex<Int8Engine> = std::sync::Mutex::new(Int8Engine::new());
    static SCENE: std::sync::Mutex<Scene> = std::sync::Mutex::new(Scene::new());
    let model = Model::from_bytes(model).unwrap_or_else(|e| panic!("model: {e}"));
    let mut engine = ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut int8 = INT8.lock().unwrap_or_else(|e| e.into_inner());
    let mut scene = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut s = String::new();
    for sc in scenes {
        scene.clear();
        for (k, t, p) in &sc.instances {
            scene.add(*k, *t, p).unwrap_or_else(|e| panic!("scene {}: {e}", sc.id));
        }
        let pred = engine.predict(&model, &*scene).unwrap_or_else(|e| panic!("scene {}: {e}", sc.id));
        if model.is_int8() {
            // the C API runs `Engine`; the int8-only `Int8Engine` must give the same bits (its documented promise)
            let small = int8.predict(&model, &*scene).unwrap_or_else(|e| panic!("scene {}: Int8Engine: {e}", sc.id));
            assert!(small.counters == pred.counters, "scene {}: Int8Engine counters differ", sc.id);
            assert_eq!(small.agents.len(), pred.agents.len(), "scene {}", sc.id);
            for (a, b) in small.agents.iter().zip(pred.agents) {
                let same = a.track == b.track
                    && a.disp().iter().map(|v| v.to_bits()).eq(b.disp().iter().map(|v| v.to_bits()))
                    && a.prob().iter().map(|v| v.to_bits()).eq(b.prob().iter().map(|v| v.to_bits()))
                    && a.world().iter().flatten().flatten().map(|v| v.to_bits()).eq(b
                        .world()
                        .iter()
                        .flatten()
                        .flatten()
                        .map(|v| v.to_bits()));
                assert!(same, "scene {} agent {}: Int8Engine differs from Engine", sc.id, a.track);
            }
        }
        write_prediction(&mut s, sc.id, &pred);
    }
    s
}

/// The engine of the C ABI's `TPCN_ENGINE_INT8_SMALL`, as the firmware's int8-small configuration (8-bit
/// activation words: 8-bit models only).
pub type SmallEngine = Int8Engine<1024, 128, 1024, 16, 32, 64, 512, u8>;
/// The scene of `TPCN_ENGINE_INT8_SMALL`.
pub type SmallScene = Scene<2048, 128>;

/// What the C ABI's engine kind `kind` (`tpcn::ffi::TPCN_ENGINE_INT8` or `TPCN_ENGINE_INT8_SMALL`) gives for
/// `scenes`, computed with the Rust engine and scene of that kind's capacities ([`Int8Engine`] and [`Scene`];
/// [`SmallEngine`] and [`SmallScene`]): as [`expected_output`], and a scene the kind cannot hold is the line
/// `scene ID rejected at scene_set` (the scene's capacity) or `scene ID rejected at predict` (the engine's), and
/// every scene `rejected at init` where the kind refuses the model (the small kind and a 12-bit model).
pub fn expected_output_kind(model: &[u8], scenes: &[FlatScene], kind: u32) -> String {
    static INT8: std::sync::Mutex<Int8Engine> = std::sync::Mutex::new(Int8Engine::new());
    static SCENE: std::sync::Mutex<Scene> = std::sync::Mutex::new(Scene::new());
    static SMALL: std::sync::Mutex<SmallEngine> = std::sync::Mutex::new(SmallEngine::new());
    static SMALL_SCENE: std::sync::Mutex<SmallScene> = std::sync::Mutex::new(SmallScene::new());
    let model = Model::from_bytes(model).unwrap_or_else(|e| panic!("model: {e}"));
    let mut s = String::new();
    macro_rules! run {
        ($engine:expr, $scene:expr) => {{
            let mut engine = $engine.lock().unwrap_or_else(|e| e.into_inner());
            let mut scene = $scene.lock().unwrap_or_else(|e| e.into_inner());
            // a model the kind does not run at all (the small kind and a 12-bit model): refused at init
            let refused = engine.check(&model).is_err();
            for sc in scenes {
                if refused {
                    let _ = writeln!(s, "scene {} rejected at init", sc.id);
                    continue;
                }
                scene.clear();
                if sc.instances.iter().any(|(k, t, p)| scene.add(*k, *t, p).is_err()) {
                    let _ = writeln!(s, "scene {} rejected at scene_set", sc.id);
                    continue;
                }
                match engine.predict(&model, &*scene) {
                    Ok(pred) => write_prediction(&mut s, sc.id, &pred),
                    Err(_) => {
                        let _ = writeln!(s, "scene {} rejected at predict", sc.id);
                    }
                }
            }
        }};
    }
    match kind {
        tpcn::ffi::TPCN_ENGINE_INT8 => run!(INT8, SCENE),
        tpcn::ffi::TPCN_ENGINE_INT8_SMALL => run!(SMALL, SMALL_SCENE),
        _ => panic!("expected_output_kind: kind {kind} is not an int8 kind"),
    }
    s
}

/// One prediction in the text format of `print_counters` and `print_agent` (`ffi_tests/c/common.h`).
fn write_prediction(s: &mut String, id: i64, pred: &tpcn::Prediction<'_>) {
    let c = &pred.counters;
    let _ = writeln!(
        s,
        "scene {} agents {} used {} cropped {} instances {} voxels {} {} {} {} neighbours {} {} {} {}",
        id,
        pred.agents.len(),
        c.points_used,
        c.points_cropped,
        c.instances,
        c.voxels[0],
        c.voxels[1],
        c.voxels[2],
        c.voxels[3],
        c.neighbours[0],
        c.neighbours[1],
        c.neighbours[2],
        c.neighbours[3]
    );
    for a in pred.agents {
        let _ = write!(s, "agent {} {} {} disp", a.track, a.instance, a.modes);
        for d in a.disp() {
            let _ = write!(s, " {:08x}", d.to_bits());
        }
        s.push_str(" prob");
        for p in a.prob() {
            let _ = write!(s, " {:08x}", p.to_bits());
        }
        s.push_str(" world");
        for v in a.world().iter().flatten().flatten() {
            let _ = write!(s, " {:016x}", v.to_bits());
        }
        s.push('\n');
    }
}

/// Extra compiler flags from `TPCN_FFI_CFLAGS`.
pub fn extra_flags() -> Vec<String> {
    std::env::var("TPCN_FFI_CFLAGS").unwrap_or_default().split_whitespace().map(String::from).collect()
}

/// The runner prefix from `TPCN_FFI_RUNNER` (empty: run directly).
pub fn runner() -> Vec<String> {
    std::env::var("TPCN_FFI_RUNNER").unwrap_or_default().split_whitespace().map(String::from).collect()
}

/// Compiles and links one program against `libtpcn.a` with the documented link line (`-ltpcn -lm`).
/// `lang` is `c` (C11) or `c++` (C++17).
pub fn compile(lang: &str, sources: &[PathBuf], include: &[&Path], out: &Path) {
    let root = root();
    let (compiler, std) = match lang {
        "c" => (std::env::var("CC").unwrap_or_else(|_| "cc".into()), "-std=c11"),
        _ => (std::env::var("CXX").unwrap_or_else(|_| "c++".into()), "-std=c++17"),
    };
    let mut cmd = Command::new(compiler);
    cmd.args([std, "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-pedantic"]);
    cmd.arg("-I").arg(root.join("include"));
    for i in include {
        cmd.arg("-I").arg(i);
    }
    cmd.args(extra_flags());
    cmd.args(sources).arg("-o").arg(out);
    cmd.arg("-L").arg(staticlib_dir()).args(["-ltpcn", "-lm"]);
    run(&mut cmd);
}

/// Runs a compiled program (under [`runner`]) and returns its stdout.
pub fn run_program(program: &Path, args: &[&std::ffi::OsStr]) -> String {
    let r = runner();
    let mut cmd = match r.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(program);
            c
        }
        None => Command::new(program),
    };
    cmd.args(args);
    run(&mut cmd)
}
