//! The C ABI from C and C++: compiles `ffi_tests/c/test_api.c` (C11), `ffi_tests/cpp/test_api.cpp` (C++17, through
//! `include/tpcn.hpp`) and `ffi_tests/examples/planner.cpp` against `target/release/libtpcn.a` with the documented
//! link line, runs them on the committed fixture scenes, and compares what they print with the Rust API's
//! predictions for the same scenes and blob, bit for bit. Also checks that `include/tpcn.h` compiles as C99 and as
//! C++ with `-Wall -Wextra -Werror -pedantic`.

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

use tpcn_ffi_tests::*;

fn compare(what: &str, got: &str, want: &str) {
    let (g, w): (Vec<&str>, Vec<&str>) = (got.lines().collect(), want.lines().collect());
    for (i, (a, b)) in g.iter().zip(&w).enumerate() {
        assert_eq!(a, b, "{what}: line {} differs from the Rust API", i + 1);
    }
    assert_eq!(g.len(), w.len(), "{what}: {} lines, the Rust API gives {}", g.len(), w.len());
}

fn os(p: &Path) -> &OsStr {
    p.as_os_str()
}

/// The shipped model (12-bit activations: the small kind, 8-bit words, refuses it at predict) and its 8-bit
/// conversion (`models/default-a8.tpcn`, which the small kind runs).
#[test]
fn c_and_cpp_programs_match_the_rust_api() {
    programs_match("c_api", model_blob());
    programs_match("c_api_a8", std::fs::read(root().join("models/default-a8.tpcn")).unwrap());
}

fn programs_match(name: &str, model: Vec<u8>) {
    let root = root();
    let work = work_dir(name);
    let bits = tpcn::Model::from_bytes(&model).unwrap().act_format().bits();
    std::fs::write(work.join("model.tpcn"), &model).unwrap();
    std::fs::write(work.join("model_blob.h"), embed_header("tpcn_test_model", &model)).unwrap();
    let capacity = work.join("capacity");
    std::fs::create_dir_all(&capacity).unwrap();
    for (name, bytes) in capacity_blobs() {
        std::fs::write(capacity.join(name), bytes).unwrap();
    }
    let scenes = fixture_scenes();
    assert!(scenes.len() >= 3, "AV1, AV2 and synthetic scenes");
    std::fs::write(work.join("scenes.txt"), scene_dump(&scenes)).unwrap();
    let want = expected_output(&model, &scenes);
    assert_eq!(want.lines().filter(|l| l.starts_with("scene ")).count(), scenes.len());

    let c_dir = root.join("ffi_tests/c");
    let c_bin = work.join("test_api_c");
    compile("c", &[c_dir.join("test_api.c")], &[&work, &c_dir], &c_bin);
    let (views, copies) = (work.join("c_views.txt"), work.join("c_copies.txt"));
    let (int8, small) = (work.join("c_int8.txt"), work.join("c_int8_small.txt"));
    let out = run_program(
        &c_bin,
        &[
            os(&work.join("model.tpcn")),
            os(&work.join("scenes.txt")),
            os(&capacity),
            os(&views),
            os(&copies),
            os(&int8),
            os(&small),
        ],
    );
    println!("{out}");
    assert!(out.contains(" failed") && out.trim_end().ends_with(", 0 failed"), "{out}");
    // tpcn_engine_has_probabilities is the model's mode_scores
    let scores = tpcn::Model::from_bytes(&model).unwrap().config().mode_scores;
    assert!(out.lines().any(|l| l == format!("probabilities {}", u32::from(scores))), "{out}");
    // engine A predicted every scene, then every scene again in reverse order
    let reversed: Vec<&FlatScene> = scenes.iter().rev().collect();
    let want_twice = want.clone() + &expected_output_of(&model, &reversed);
    compare("C, zero-copy views, two passes", &std::fs::read_to_string(&views).unwrap(), &want_twice);
    compare("C, copies (embedded blob, second engine)", &std::fs::read_to_string(&copies).unwrap(), &want);
    // the int8 kinds: the Rust engines of their capacities, and on every scene they hold the all-precision
    // engine's bits (the shipped model is int8)
    assert!(tpcn::Model::from_bytes(&model).unwrap().is_int8(), "the C tests' model is the int8 one");
    let int8_out = std::fs::read_to_string(&int8).unwrap();
    compare("C, TPCN_ENGINE_INT8", &int8_out, &expected_output_kind(&model, &scenes, tpcn::ffi::TPCN_ENGINE_INT8));
    compare("C, TPCN_ENGINE_INT8 = TPCN_ENGINE_ANY", &int8_out, &want);
    let small_out = std::fs::read_to_string(&small).unwrap();
    let small_want = expected_output_kind(&model, &scenes, tpcn::ffi::TPCN_ENGINE_INT8_SMALL);
    compare("C, TPCN_ENGINE_INT8_SMALL", &small_out, &small_want);
    let (mut held, mut rejected) = (0, 0);
    for block in small_out.split("scene ").filter(|b| !b.is_empty()) {
        if block.contains(" rejected at ") {
            rejected += 1;
        } else {
            held += 1;
            assert!(want.contains(&format!("scene {block}")), "TPCN_ENGINE_INT8_SMALL differs from TPCN_ENGINE_ANY");
        }
    }
    println!(
        "TPCN_ENGINE_INT8_SMALL: {held} fixture scenes predicted as TPCN_ENGINE_ANY, {rejected} over its capacity"
    );
    if bits == 8 {
        assert!(held > 0, "the small kind predicts some fixture scene");
    } else {
        assert!(held == 0 && rejected == scenes.len(), "the small kind refuses a {bits}-bit model");
    }

    let cpp_bin = work.join("test_api_cpp");
    compile("c++", &[root.join("ffi_tests/cpp/test_api.cpp")], &[&c_dir], &cpp_bin);
    let cpp_out = work.join("cpp.txt");
    let (cpp_int8, cpp_small) = (work.join("cpp_int8.txt"), work.join("cpp_int8_small.txt"));
    let out = run_program(
        &cpp_bin,
        &[os(&work.join("model.tpcn")), os(&work.join("scenes.txt")), os(&cpp_out), os(&cpp_int8), os(&cpp_small)],
    );
    println!("{out}");
    assert!(out.trim_end().ends_with(", 0 failed"), "{out}");
    compare("C++ wrapper", &std::fs::read_to_string(&cpp_out).unwrap(), &want);
    compare("C++ wrapper, tpcn::int8_storage", &std::fs::read_to_string(&cpp_int8).unwrap(), &want);
    compare("C++ wrapper, tpcn::int8_small_storage", &std::fs::read_to_string(&cpp_small).unwrap(), &small_want);
}

/// The header alone, as C99 and as C++11/C++17, every warning an error; the wrapper as C++17.
#[test]
fn headers_compile_cleanly() {
    let root = root();
    let work = work_dir("headers");
    let src = work.join("use.c");
    std::fs::write(
        &src,
        "#include \"tpcn.h\"\n\
         int tpcn_header_check(void);\n\
         int tpcn_header_check(void) { tpcn_status s = TPCN_STATUS_OK; return (int)s + (int)TPCN_ENGINE_SIZE; }\n",
    )
    .unwrap();
    let hpp = work.join("use.cpp");
    std::fs::write(&hpp, "#include \"tpcn.hpp\"\nint tpcn_wrapper_check();\nint tpcn_wrapper_check() { return tpcn::engine().valid(); }\n")
        .unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    let strict = ["-Wall", "-Wextra", "-Werror", "-pedantic", "-c"];
    let cases: [(&str, &[&str], &Path); 5] = [
        (&cc, &["-std=c99"], &src),
        (&cc, &["-std=c11"], &src),
        (&cxx, &["-x", "c++", "-std=c++11"], &src),
        (&cxx, &["-x", "c++", "-std=c++17"], &src),
        (&cxx, &["-std=c++17", "-fno-exceptions"], &hpp),
    ];
    for (i, (compiler, std, file)) in cases.iter().enumerate() {
        let obj = work.join(format!("use{i}.o"));
        run(Command::new(compiler)
            .args(*std)
            .args(strict)
            .arg("-I")
            .arg(root.join("include"))
            .arg(file)
            .arg("-o")
            .arg(obj));
    }
}

/// The example planner replays an AV1 log: one step per frame from 19 on, and the first step's forecast is the
/// Rust API's for the imported scene of the same file (`tests/fixtures/av1_val.tpcnd`, scene 3463).
#[test]
fn planner_example_replays_an_av1_log() {
    let root = root();
    let work = work_dir("planner");
    let model = model_blob();
    std::fs::write(work.join("model.tpcn"), &model).unwrap();
    let bin = work.join("planner");
    compile("c++", &[root.join("ffi_tests/examples/planner.cpp")], &[], &bin);
    let log = root.join("tests/fixtures/av1/3463.csv");
    let out = run_program(&bin, &[os(&work.join("model.tpcn")), os(&log)]);
    let steps: Vec<&str> = out.lines().filter(|l| l.starts_with("step ")).collect();
    assert_eq!(steps.len(), 50 - 19, "{out}");
    assert!(out.lines().last().unwrap_or("").starts_with("summary steps=31 "), "{out}");
    let field = |line: &str, key: &str| -> Vec<String> {
        let at = line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len();
        line[at..].split_whitespace().map(String::from).collect()
    };
    // the Rust API on the imported scene
    let scenes = fixture_scenes();
    let scene = scenes.iter().find(|s| s.id == 3463).expect("scene 3463 in av1_val.tpcnd");
    let mut sc: Box<tpcn::Scene> = Box::default();
    for (k, t, p) in &scene.instances {
        sc.add(*k, *t, p).unwrap();
    }
    let m = tpcn::Model::from_bytes(&model).unwrap();
    let want = {
        static ENGINE: std::sync::Mutex<tpcn::Engine> = std::sync::Mutex::new(tpcn::Engine::new());
        let mut e = ENGINE.lock().unwrap();
        let p = e.predict(&m, &sc).unwrap();
        (p.agents.len(), p.agents[0].track, p.agents[0].world[0][29], p.agents[0].disp[0], p.agents[0].prob[0])
    };
    let first = steps[0];
    assert!(first.starts_with("step 19 t=1.9"), "{first}");
    let end = field(first, "best_end=");
    let (x, y): (f64, f64) = (end[0].parse().unwrap(), end[1].parse().unwrap());
    assert_eq!((x.to_bits(), y.to_bits()), (want.2[0].to_bits(), want.2[1].to_bits()), "{first}");
    assert_eq!(field(first, "agents=")[0], want.0.to_string());
    assert_eq!(field(first, "target=")[0], want.1.to_string());
    assert_eq!(field(first, "disp=")[0], format!("{:.4}", want.3));
    assert_eq!(field(first, "prob=")[0], format!("{:.4}", want.4));
    for s in &steps {
        let us: f64 = field(s, "latency_us=")[0].parse().unwrap();
        assert!(us > 0.0 && us.is_finite(), "{s}");
    }
    println!("{}", out.lines().last().unwrap_or(""));
}
