#![no_main]
//! `mate_fuzz` target `plan` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = mate_fuzz::Decoder::by_name("plan").map(|d| d.check(data));
});
