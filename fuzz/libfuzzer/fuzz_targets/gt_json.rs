#![no_main]
//! `mate_fuzz` target `gt-json` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = mate_fuzz::Decoder::by_name("gt-json").map(|d| d.check(data));
});
