//! Cyberware Echo (binary and old-header variants): parse, then the scan and the raw samples.
#![no_main]
use faceexpr::formats::echo::parse_echo_with;
use faceexpr::formats::limits::Limits;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = Limits::new(1 << 20).unwrap();
    if let Ok(f) = parse_echo_with(data, &limits) {
        let _ = f.to_scan();
        let _ = f.raw_scan_order();
    }
});
