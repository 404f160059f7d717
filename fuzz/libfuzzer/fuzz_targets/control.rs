#![no_main]
//! `mate_fuzz` target `control` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = mate_fuzz::Decoder::by_name("control").map(|d| d.check(data));
});
