#![no_main]
//! `mate_fuzz` target `reply` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = mate_fuzz::Decoder::by_name("reply").map(|d| d.check(data));
});
