//! Hosted checker: the firmware's run on a hosted target (the x86_64 reference, aarch64 Linux under
//! `qemu-aarch64`), reading the model and scene dump from files.
//!
//! Usage: `check MODEL.tpcn SCENES.bin` (prints the report of `tpcn_firmware::run`; exit status 0 on success).

use std::io::Write as _;

use tpcn_firmware::probe::{self, Painter};
use tpcn_firmware::{State, Take};

/// Engine, scene and buffers: static memory, as on the firmware.
static STATE: Take<State> = Take::new(State::new());

/// Stack of the thread that forecasts, and the part of it painted (below the probe's frame).
const THREAD_STACK: usize = 4 << 20;
const PAINTED: usize = 1 << 20;

struct Out(std::io::StdoutLock<'static>);

impl core::fmt::Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        self.0.write_all(s.as_bytes()).map_err(|_| core::fmt::Error)
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, model, scenes] = args.as_slice() else {
        eprintln!("usage: check MODEL.tpcn SCENES.bin");
        std::process::exit(2);
    };
    let read = |p: &String| {
        std::fs::read(p).unwrap_or_else(|e| {
            eprintln!("error: {p}: {e}");
            std::process::exit(2)
        })
    };
    let (model, scenes) = (read(model), read(scenes));
    let worker = std::thread::Builder::new().stack_size(THREAD_STACK).spawn(move || {
        let Some(st) = STATE.take() else { return Err("state taken twice".to_string()) };
        let mut out = Out(std::io::stdout().lock());
        // The thread's stack is THREAD_STACK bytes below its start; paint 1 MiB of it.
        let mut probe = Painter::new(probe::sp() - PAINTED);
        let r = tpcn_firmware::run(&mut out, &mut probe, &mut st.engine, &mut st.scene, &mut st.buf, &model, &scenes);
        match r {
            Ok(_) if probe.exhausted => Err("the painted stack was used up".to_string()),
            Ok(sum) => {
                writeln!(out.0, "done ok {} rejected {} stack_peak {}", sum.ok, sum.rejected, sum.stack_peak)
                    .map_err(|e| e.to_string())?;
                out.0.flush().map_err(|e| e.to_string())
            }
            Err(e) => Err(e.to_string()),
        }
    });
    let result = match worker.map(|w| w.join()) {
        Ok(Ok(r)) => r,
        Ok(Err(_)) => Err("the worker thread panicked".to_string()),
        Err(e) => Err(format!("cannot start the worker thread: {e}")),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
