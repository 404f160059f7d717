#![no_main]
//! The `mate_fuzz` compact-reply targets under libFuzzer: the first byte picks the encoding
//! (of `mate_fuzz::targets::encodings()`), the rest is the reply.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let encodings = mate_fuzz::targets::encodings();
    if let Some((&pick, reply)) = data.split_first() {
        let e = encodings[pick as usize % encodings.len()];
        let _ = mate_fuzz::Decoder::Compact(e).check(reply);
    }
});
