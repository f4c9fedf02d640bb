//! The engine and scene sizes that README.md, docs/ENGINE.md and docs/EMBEDDED.md quote are the ones `size_of`
//! gives on this (64-bit) host.
//!
//! The form, documented in docs/ENGINE.md: a size the docs state for a type is written as digits with thousands
//! commas followed by ` B` (`2,096,936 B`), on a line that names the type before it: `` `Int8Engine` ``,
//! `` `Engine` `` or `` `Scene` `` for the default capacities, or the type with its capacities written out
//! (`` `Int8Engine<1024, 128, 1024, 16, 32, 64, 512>` ``, `` `Scene<8192, 1024>` ``; `Int8Engine`'s activation word
//! last where it is `u8`: `` `Int8Engine<1024, 128, 1024, 16, 32, 64, 512, u8>` ``). The nearest such name before
//! the number is the one it is checked against. `N B` is used for nothing else in these files; other byte counts
//! (blobs, 32-bit firmware measurements) are written `N bytes`. The firmware's measured sections
//! (`ffi_tests/firmware/measure.sh` under QEMU) are not checked here: there is no cheap way to rerun them.

use std::mem::size_of;

use tpcn::{Engine, Int8Engine, Scene};

const DOCS: [&str; 3] = ["README.md", "docs/ENGINE.md", "docs/EMBEDDED.md"];

/// Every configuration the docs may quote: (type name, capacities, `size_of`). A new configuration in the docs
/// needs a row here.
fn known() -> Vec<(&'static str, Vec<usize>, usize)> {
    vec![
        ("Int8Engine", vec![8192, 1024, 4096, 55, 32, 64, 512], size_of::<Int8Engine>()),
        ("Int8Engine", vec![1024, 128, 1024, 16, 32, 64, 512], size_of::<Int8Engine<1024, 128, 1024, 16>>()),
        // 8-bit activation words (a last capacity `u8`, read as the word's size 1)
        (
            "Int8Engine",
            vec![8192, 1024, 4096, 55, 32, 64, 512, 1],
            size_of::<Int8Engine<8192, 1024, 4096, 55, 32, 64, 512, u8>>(),
        ),
        (
            "Int8Engine",
            vec![1024, 128, 1024, 16, 32, 64, 512, 1],
            size_of::<Int8Engine<1024, 128, 1024, 16, 32, 64, 512, u8>>(),
        ),
        ("Engine", vec![8192, 1024, 8192, 256, 32, 64, 512], size_of::<Engine>()),
        ("Engine", vec![4096, 512, 4096, 64, 16, 64, 128], size_of::<Engine<4096, 512, 4096, 64, 16, 64, 128>>()),
        ("Engine", vec![2048, 256, 2048, 32, 16, 64, 128], size_of::<Engine<2048, 256, 2048, 32, 16, 64, 128>>()),
        ("Engine", vec![512, 64, 512, 16, 32, 64, 512], size_of::<Engine<512, 64, 512, 16>>()),
        ("Scene", vec![8192, 1024], size_of::<Scene>()),
        ("Scene", vec![2048, 128], size_of::<Scene<2048, 128>>()),
        ("Scene", vec![1024, 128], size_of::<Scene<1024, 128>>()),
    ]
}

fn defaults(name: &str) -> Vec<usize> {
    match name {
        "Int8Engine" => vec![8192, 1024, 4096, 55, 32, 64, 512],
        "Engine" => vec![8192, 1024, 8192, 256, 32, 64, 512],
        _ => vec![8192, 1024],
    }
}

/// `(value, start)` of every `d{1,3}(,ddd)+ B` on the line (a word boundary on both sides).
fn quoted_sizes(line: &str) -> Vec<(usize, usize)> {
    let b = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let boundary = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b',' || b[i - 1] == b'.');
        if !(boundary && b[i].is_ascii_digit()) {
            i += 1;
            continue;
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_digit() || (b[i] == b',' && i + 1 < b.len() && b[i + 1].is_ascii_digit())) {
            i += 1;
        }
        let text = &line[start..i];
        let grouped = text.contains(',')
            && text.split(',').skip(1).all(|g| g.len() == 3)
            && text.split(',').next().is_some_and(|g| g.len() <= 3);
        let unit = line[i..].starts_with(" B") && !line[i + 2..].starts_with(|c: char| c.is_ascii_alphanumeric());
        if grouped && unit {
            out.push((text.replace(',', "").parse().unwrap(), start));
        }
    }
    out
}

/// The type named nearest before `end`: its name and capacities (the defaults when none are written).
fn named_type(line: &str, end: usize) -> Option<(&'static str, Vec<usize>)> {
    let head = &line[..end];
    let mut best: Option<(usize, &'static str)> = None;
    for name in ["Int8Engine", "Engine", "Scene"] {
        let mut from = 0;
        while let Some(k) = head[from..].find(name) {
            let at = from + k;
            let before_ok = at == 0 || !head.as_bytes()[at - 1].is_ascii_alphanumeric();
            let after = head.as_bytes().get(at + name.len()).copied();
            let after_ok = !after.is_some_and(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b':');
            let nearer = match best {
                Some((b, _)) => at > b,
                None => true,
            };
            if before_ok && after_ok && nearer {
                best = Some((at, name));
            }
            from = at + name.len();
        }
    }
    let (at, name) = best?;
    let rest = &head[at + name.len()..];
    let caps = match rest.strip_prefix('<').and_then(|r| r.split_once('>')) {
        Some((args, _)) => args
            .split(',')
            .map(|a| match a.trim() {
                "u8" => 1, // the activation word (Int8Engine's last parameter): its size
                a => a.parse().expect("a capacity list of numbers (and an activation word u8)"),
            })
            .collect(),
        None => defaults(name),
    };
    Some((name, caps))
}

#[test]
fn engine_sizes_quoted_in_the_docs_are_size_of() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let known = known();
    let mut checked = 0;
    let mut errors = Vec::new();
    for doc in DOCS {
        let text = std::fs::read_to_string(format!("{root}/{doc}")).unwrap();
        for (n, line) in text.lines().enumerate() {
            for (value, start) in quoted_sizes(line) {
                let at = format!("{doc}:{}", n + 1);
                let Some((name, caps)) = named_type(line, start) else {
                    errors.push(format!("{at}: {value} B names no type (`Int8Engine`, `Engine`, `Scene`) before it"));
                    continue;
                };
                match known.iter().find(|(k, c, _)| *k == name && *c == caps) {
                    None => errors.push(format!("{at}: {name}<{caps:?}> is not in docs_sizes.rs's known() list")),
                    Some((_, _, size)) if *size != value => {
                        errors.push(format!("{at}: {name}<{caps:?}> quoted as {value} B, size_of is {size} B"))
                    }
                    Some(_) => checked += 1,
                }
            }
        }
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    // README (Int8Engine), ENGINE.md (three Engine configurations, Int8Engine, Scene), EMBEDDED.md (four firmware
    // configurations): a doc that stops quoting them in the checked form should fail here, not pass silently.
    assert!(checked >= 10, "only {checked} sizes in the checked form");
}

#[test]
fn the_parser_reads_the_documented_form() {
    let line = "| `Int8Engine<1024, 128, 1024, 16, 32, 64, 512>` | 344,616 B | 2 MiB = 2,097,152 | `Scene` 163,872 B |";
    let sizes = quoted_sizes(line);
    assert_eq!(sizes.iter().map(|s| s.0).collect::<Vec<_>>(), [344_616, 163_872]);
    assert_eq!(named_type(line, sizes[0].1), Some(("Int8Engine", vec![1024, 128, 1024, 16, 32, 64, 512])));
    assert_eq!(named_type(line, sizes[1].1), Some(("Scene", vec![8192, 1024])));
    assert_eq!(named_type("`Int8Engine::new()` is 2,096,936 B", 22), None);
}
