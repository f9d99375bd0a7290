//! The BARN world table (`data/barn/worlds.csv`) and the `.npy` reader of the BARN dataset.
#![no_main]

#[path = "../calls/sim.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::barn(data);
});
