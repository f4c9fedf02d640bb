//! Bare-metal firmware (docs/EMBEDDED.md): validates the linked-in model, forecasts the linked-in scenes and the
//! capacity-filled scene from static memory, prints the report over semihosting and exits through semihosting
//! (status 0 only when every step succeeded). A fault (e.g. a stack overflow into unmapped memory) exits with 1.
#![no_std]
#![no_main]

use core::fmt::Write;

use tpcn_firmware::probe::Painter;
use tpcn_firmware::{State, Take};

#[cfg(target_arch = "aarch64")]
#[path = "aarch64.rs"]
mod rt;
#[cfg(target_arch = "arm")]
#[path = "cortex_m.rs"]
mod rt;
#[cfg(target_arch = "riscv32")]
#[path = "riscv32.rs"]
mod rt;

/// The model blob, in its own output section (`.model`) so its size is reported apart from the code's rodata.
#[link_section = ".model"]
static MODEL: [u8; include_bytes!(env!("TPCN_FW_MODEL")).len()] = *include_bytes!(env!("TPCN_FW_MODEL"));

/// The scene dump (docs/EMBEDDED.md, "Scene dump"), in its own output section (`.scenes`): test data, not part of
/// what an application would link.
#[link_section = ".scenes"]
static SCENES: [u8; include_bytes!("../../../scenes.bin").len()] = *include_bytes!("../../../scenes.bin");

/// Engine, scene and point buffer: all zeros, so `.bss` (no flash).
static STATE: Take<State> = Take::new(State::new());

/// Line-buffered semihosting console.
struct Console {
    buf: [u8; 1024],
    len: usize,
}

impl Console {
    fn flush(&mut self) {
        if self.len > 0 {
            if let Some(s) = self.buf.get(..self.len) {
                rt::write(s);
            }
            self.len = 0;
        }
    }
}

impl Write for Console {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for &b in s.as_bytes() {
            if self.len == self.buf.len() {
                self.flush();
            }
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = b;
                self.len += 1;
            }
            if b == b'\n' {
                self.flush();
            }
        }
        Ok(())
    }
}

/// Entry from the startup code (`.data` copied, `.bss` zeroed, FPU on, stack set).
#[no_mangle]
extern "C" fn tpcn_main() -> ! {
    let mut out = Console { buf: [0; 1024], len: 0 };
    let _ = writeln!(out, "tpcn firmware {} on {}", tpcn::VERSION, rt::MACHINE);
    let ok = match STATE.take() {
        Some(st) => {
            let mut probe = Painter::new(rt::stack_bottom());
            let r =
                tpcn_firmware::run(&mut out, &mut probe, &mut st.engine, &mut st.scene, &mut st.buf, &MODEL, &SCENES);
            match r {
                Ok(sum) if !probe.exhausted => {
                    let _ = writeln!(out, "done ok {} rejected {} stack_peak {}", sum.ok, sum.rejected, sum.stack_peak);
                    true
                }
                Ok(_) => {
                    let _ = writeln!(out, "error: the painted stack was used up");
                    false
                }
                Err(e) => {
                    let _ = writeln!(out, "error: {e}");
                    false
                }
            }
        }
        None => false,
    };
    out.flush();
    rt::exit(ok)
}
