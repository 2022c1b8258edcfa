//! SGI (the Echo `.color` texture and `.sgi`/`.rgb` images): decode within a small budget; a
//! decoded image must encode and decode back to the same pixels.
#![no_main]
use faceexpr::formats::limits::Limits;
use faceexpr::formats::sgi::{decode_sgi_with, encode_sgi};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = Limits::new(1 << 20).unwrap();
    if let Ok(img) = decode_sgi_with(data, &limits) {
        let bytes = encode_sgi(img.width, img.height, img.channels, &img.data, "fuzz").unwrap();
        let back = decode_sgi_with(&bytes, &limits).unwrap();
        assert_eq!(back.data, img.data);
    }
});
