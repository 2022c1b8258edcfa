//! Unit tests of the Echo codec: docs/spec/echo-format.md section 9 values on the shared test vectors and the
//! real `fran_cut`, plus hostile headers built in memory.

use super::*;
use crate::error::Error;
use crate::grid::CylGrid;
use crate::scan::Scan;
use std::path::PathBuf;

/// The shared real-data folder, or None.
pub(crate) fn data_dir() -> Option<PathBuf> {
    let env = std::env::var_os("FACEEXPR_DATA_DIR").map(PathBuf::from);
    let sib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    env.into_iter().chain(std::iter::once(sib)).find(|p| p.is_dir())
}

/// Why the real-data tests are `#[ignore]`d: `cargo test` reports them as ignored (not as passed)
/// when the data is absent; `.ci/run` adds `--include-ignored` when `../shared/data` is there.
const NEEDS_DATA: &str = "needs ../shared/data or FACEEXPR_DATA_DIR (cargo test -- --include-ignored)";

/// A file of the shared real-data folder. Panics (the test fails) when it is missing: the tests
/// that call this are ignored by default and only run when the data is known to be there.
fn data_file(rel: &str) -> PathBuf {
    match data_dir().map(|d| d.join(rel)).filter(|p| p.is_file()) {
        Some(p) => p,
        None => panic!("{rel} not found: {NEEDS_DATA}"),
    }
}

fn tiny_portable_bytes() -> Vec<u8> {
    let mut b = b"Cyberware Digitizer Data\nNAME=tiny\nDATE=Thu Jan  1 00:00:00 1970\nSPACE=CYLINDRICAL\n\
NLG=4\nLGINCR=1570796\nLGMIN=0\nLGMAX=3\nNLT=3\nLTINCR=1000\nLTMIN=0\nLTMAX=2\nRMIN=0\nRMAX=131068\n\
RSHIFT=2\nLGSHIFT=0\nSCALE=100.00\nRPROP=100.00\nDATA=\n"
        .to_vec();
    for v in [
        0x61a8u16, 0x61a8, 0x61a8, 0x61a8, 0x8000, 0x30d4, 0xff06, 0x0000, 0x7fff, 1, 2, 3,
    ] {
        b.extend_from_slice(&v.to_be_bytes());
    }
    b
}

fn check_tiny(f: &EchoFile) {
    let h = &f.header;
    assert_eq!((h.nlt, h.nlg, h.rshift, h.lgincr, h.ltincr), (3, 4, 2, 1570796, 1000));
    assert_eq!(h.name, "tiny");
    assert_eq!(f.raw_at(0, 0), Some(25000));
    assert_eq!(f.raw_at(1, 1), Some(VOID));
    assert_eq!(f.raw_at(0, 2), Some(-250));
    assert_eq!(f.raw_at(2, 2), Some(32767));
    let scan = f.to_scan().unwrap();
    let w = 4;
    let at = |lt: usize, lg: usize| scan.range[(2 - lt) * w + lg];
    assert_eq!(at(0, 0), 100.0);
    assert!(at(1, 1).is_nan());
    assert_eq!(at(2, 1), 50.0);
    assert_eq!(at(0, 2), -1.0);
    assert_eq!(at(2, 2), 131.068);
    assert_eq!(at(2, 3), 0.012);
    // canonical point of lg1 lt2: (50, 2, ~-1.6e-5)
    let p = scan.grid.point(1.0, 0.0, at(2, 1) as f64);
    assert!((p[0] - 50.0).abs() < 1e-9 && (p[1] - 2.0).abs() < 1e-12 && (p[2] + 1.6e-5).abs() < 1e-6);
}

#[test]
fn tiny_in_memory_matches_spec_9_3() {
    let b = tiny_portable_bytes();
    let f = parse_echo(&b).unwrap();
    assert_eq!(f.header.data_offset, 224);
    check_tiny(&f);
}

#[test]
#[ignore = "needs ../shared/data or FACEEXPR_DATA_DIR (cargo test -- --include-ignored)"]
fn tiny_vector_files_match_spec() {
    let p = data_file("echo-vectors/tiny_cyl.echo");
    let f = read_echo(&p).unwrap();
    assert_eq!(f.header.data_offset, 224);
    assert_eq!(f.header.kind, HeaderKind::Portable);
    check_tiny(&f);
    let p = data_file("echo-vectors/tiny_cyl_oldhdr_m68k.bin");
    let g = read_echo(&p).unwrap();
    assert_eq!(g.header.kind, HeaderKind::Binary(122));
    assert_eq!(g.header.data_offset, 122);
    assert_eq!((g.header.ltmax, g.header.lgmax, g.header.rmax), (2, 3, 131068));
    assert_eq!((g.header.scale, g.header.rprop), (100.0, 100.0));
    assert_eq!(
        g.header.binary.as_ref().map(|b| (b.ltsize, b.lgsize)),
        Some((3000, 6283184))
    );
    check_tiny(&g);
    assert_eq!(g.raw, f.raw);
}

#[test]
#[ignore = "needs ../shared/data or FACEEXPR_DATA_DIR (cargo test -- --include-ignored)"]
fn fran_matches_spec_9_1() {
    let path = data_file("fran/fran_cut");
    let f = read_echo(&path).unwrap();
    let h = &f.header;
    assert_eq!(h.data_offset, 255);
    assert_eq!((h.lgmin, h.lgmax, h.ltmin, h.ltmax), (180, 314, 119, 314));
    assert_eq!((h.rmin, h.rmax, h.rshift, h.lgshift), (0, 262136, 3, 0));
    assert_eq!(h.color.as_deref(), Some("SGI"));
    assert_eq!(h.filled.as_deref(), Some("1"));
    assert_eq!(h.date.as_deref(), Some("Wed Dec 31 19:00:00 1969"));
    for (lt, lg, raw) in [
        (0, 0, VOID),
        (119, 180, 11327),
        (216, 246, 17645),
        (200, 256, 13921),
        (314, 314, 9367),
    ] {
        assert_eq!(f.raw_at(lt, lg), Some(raw), "lt {lt} lg {lg}");
    }
    assert_eq!(f.raw.iter().filter(|&&r| r == VOID).count(), 146_980);
    let valid: Vec<i16> = f.raw.iter().copied().filter(|&r| r != VOID).collect();
    assert_eq!((valid.iter().min(), valid.iter().max()), (Some(&6439), Some(&17645)));
    let scan = f.to_scan().unwrap();
    // nose tip (lt 216, lg 246): canon (17.2742, 172.8, 140.0991) mm
    let row = 511 - 216;
    let r = scan.range[row * 512 + 246] as f64;
    let p = scan.grid.point(246.0, row as f64, r);
    for (a, b) in p.iter().zip([17.2742, 172.8, 140.0991]) {
        assert!((a - b).abs() < 1e-4, "{p:?}");
    }
    // write -> read is lossless
    let (h2, bytes) = encode_scan(&scan, Some(h)).unwrap();
    let g = parse_echo(&bytes).unwrap();
    assert_eq!(g.raw, f.raw);
    let mut want = h.clone();
    want.data_offset = 255;
    assert_eq!(g.header, want);
    assert_eq!(h2.to_pairs(), h.to_pairs());
    assert_eq!(&bytes[..255], &std::fs::read(&path).unwrap()[..255]);
}

#[test]
fn tolerant_header_crlf_trim_first_match_unknown_keys() {
    let b = tiny_portable_bytes();
    let text = String::from_utf8_lossy(&b[..224])
        .replace('\n', "\r\n")
        .replace("NAME=tiny", "NAME=  tiny  \r\nFOO=bar\r\nNAME=second\r\nXDATA=1");
    let mut bytes = text.into_bytes();
    bytes.extend_from_slice(&b[224..]);
    let f = parse_echo(&bytes).unwrap();
    assert_eq!(f.header.name, "tiny");
    assert_eq!(
        f.header.extra,
        vec![
            ("FOO".to_string(), "bar".to_string()),
            ("XDATA".to_string(), "1".to_string())
        ]
    );
    check_tiny(&f);
}

fn format_err(bytes: &[u8]) -> (Option<u64>, String) {
    match parse_echo(bytes) {
        Err(Error::Format { offset, msg, .. }) => (offset, msg),
        other => panic!("expected a format error, got {other:?}"),
    }
}

#[test]
fn hostile_headers_are_typed_errors() {
    let good = tiny_portable_bytes();
    let head = String::from_utf8_lossy(&good[..224]).to_string();
    // missing mandatory key
    let (_, msg) = format_err(head.replace("RSHIFT=2\n", "").as_bytes());
    assert!(msg.contains("RSHIFT"), "{msg}");
    // huge and overflowing grids, before any allocation
    for (nlt, nlg) in [("100000", "100000"), ("9223372036854775807", "9223372036854775807")] {
        let h = head
            .replace("NLT=3", &format!("NLT={nlt}"))
            .replace("NLG=4", &format!("NLG={nlg}"));
        let (_, msg) = format_err(h.as_bytes());
        assert!(msg.contains("exceeds"), "{msg}");
    }
    // unknown space
    let (_, msg) = format_err(head.replace("CYLINDRICAL", "SPHERICAL").as_bytes());
    assert!(msg.contains("SPHERICAL"), "{msg}");
    // no DATA= within 4 KB
    let mut long = head.replace("DATA=\n", "");
    long.push_str(&"X".repeat(5000));
    let (off, msg) = format_err(long.as_bytes());
    assert!(msg.contains("DATA=") && off == Some(4096), "{off:?} {msg}");
    // data shorter than the header says
    let (off, msg) = format_err(&good[..good.len() - 3]);
    assert_eq!(off, Some(good.len() as u64 - 3), "{msg}");
    // truncated
    assert_eq!(format_err(&good[..5]).0, Some(5));
    // truncated binary header
    let mut bin = vec![0u8; 60];
    bin[7] = 128;
    assert_eq!(format_err(&bin).0, Some(60));
    // not an echo file
    assert_eq!(format_err(b"\x89PNG\r\n\x1a\n....").0, Some(4));
}

#[test]
fn righthand_reverses_columns() {
    let good = tiny_portable_bytes();
    let mut text = String::from_utf8_lossy(&good[..224])
        .replace("SPACE=CYLINDRICAL\n", "SPACE=CYLINDRICAL\nTHETA_RIGHTHAND=TRUE\n");
    let off = text.len();
    text.truncate(off);
    let mut b = text.into_bytes();
    b.extend_from_slice(&good[224..]);
    let f = parse_echo(&b).unwrap();
    let s = f.to_scan().unwrap();
    assert!(s.grid.dtheta > 0.0);
    assert!((s.grid.theta0 + 3.0 * 1_570_796.0 * 1e-6).abs() < 1e-12);
    // column 0 is lg 3 (raw 3 at lt 2 -> 0.012 mm in row 0)
    assert_eq!(s.range[0], 0.012);
    let (_, bytes) = encode_scan(&s, Some(&f.header)).unwrap();
    let g = parse_echo(&bytes).unwrap();
    assert_eq!(g.raw, f.raw);
    assert_eq!(g.header.theta0, None);
}

#[test]
fn fresh_scan_gets_a_fitting_header() {
    let grid = CylGrid::new(8, 5, std::f64::consts::TAU / 8.0, 0.75, 0.1, -20.0).unwrap();
    let range: Vec<f32> = (0..40)
        .map(|i| if i == 7 { f32::NAN } else { 100.0 + i as f32 * 7.3 })
        .collect();
    let scan = Scan::new(grid, range.clone(), None).unwrap();
    let (h, bytes) = encode_scan(&scan, None).unwrap();
    assert!(bytes.len() >= 4096);
    assert_eq!(h.rshift, 4); // 384.7 mm / 16 um = 24044 fits, /8 um does not
    let back = parse_echo(&bytes).unwrap().to_scan().unwrap();
    assert_eq!(back.grid.theta0, 0.1);
    assert_eq!(back.grid.y0, -20.0);
    assert_eq!(back.grid.dy, 0.75);
    for (a, b) in back.range.iter().zip(&range) {
        assert!((a.is_nan() && b.is_nan()) || (a - b).abs() <= 0.008, "{a} {b}");
    }
}

#[test]
fn decode_is_independent_of_thread_count() {
    // a grid that is not a multiple of the 64-row tile, with voids and negatives
    let (nlt, nlg) = (131usize, 77usize);
    let raw: Vec<i16> = (0..nlt * nlg)
        .map(|k| {
            if k % 17 == 0 {
                VOID
            } else {
                (k as i32 * 37 % 65535 - 32767) as i16
            }
        })
        .collect();
    let mut header = EchoHeader::new(nlt as i64, nlg as i64, 800, 12272);
    header.rshift = 3;
    let f = EchoFile { header, raw };
    let run = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| f.to_scan().unwrap())
    };
    let (a, b) = (run(1), run(2));
    let bits = |s: &Scan| s.range.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    // and equals the scalar definition, sample by sample
    for i in 0..nlt {
        for j in 0..nlg {
            let want = raw_to_mm(f.raw[j * nlt + (nlt - 1 - i)], 3);
            assert_eq!(a.range[i * nlg + j].to_bits(), want.to_bits());
        }
    }
    // encode_raw inverts it exactly
    assert_eq!(encode_raw(&f.header, &a.range).unwrap(), f.raw);
}

#[test]
fn fused_decode_equals_two_step_decode() {
    let b = tiny_portable_bytes();
    for rh in [false, true] {
        let mut bytes = b.clone();
        if rh {
            let text = String::from_utf8_lossy(&b[..224])
                .replace("SPACE=CYLINDRICAL\n", "SPACE=CYLINDRICAL\nTHETA_RIGHTHAND=TRUE\n");
            bytes = text.into_bytes();
            bytes.extend_from_slice(&b[224..]);
        }
        let f = parse_echo(&bytes).unwrap();
        let off = f.header.data_offset as usize;
        let fused = decode_scan(&f.header, &bytes[off..]).unwrap();
        let two = f.to_scan().unwrap();
        assert_eq!(fused.grid, two.grid);
        let bits = |s: &Scan| s.range.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fused), bits(&two));
        assert!(decode_scan(&f.header, &bytes[off..bytes.len() - 1]).is_err());
    }
}

#[test]
#[ignore = "needs ../shared/data or FACEEXPR_DATA_DIR (cargo test -- --include-ignored)"]
fn fused_decode_equals_two_step_decode_on_fran() {
    let p = data_file("fran/fran_cut");
    let (h, s) = read_echo_scan(&p).unwrap();
    let t = read_echo(&p).unwrap().to_scan().unwrap();
    assert_eq!(h.data_offset, 255);
    assert_eq!(
        s.range.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        t.range.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
}
