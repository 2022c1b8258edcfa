//! OpenEXR scans (through the exr crate, headers checked against the budget first).
#![no_main]
use faceexpr::formats::exr::decode_exr_with;
use faceexpr::formats::limits::Limits;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = Limits::new(1 << 20).unwrap();
    let _ = decode_exr_with(data, &limits);
});
