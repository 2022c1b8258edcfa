//! Small text helpers shared by the format modules: C `atoi`-style integers, `ctime()` dates,
//! Latin-1 (header bytes <-> `String` without loss) and float formatting.

/// C `atoi`/`atol`-style integer: leading whitespace, optional sign, digits; trailing junk is
/// ignored. `None` when there are no digits or the value overflows i64.
pub fn parse_c_int(s: &str) -> Option<i64> {
    let t = s.trim_start();
    let (neg, digits) = match t.as_bytes().first() {
        Some(b'-') => (true, &t[1..]),
        Some(b'+') => (false, &t[1..]),
        _ => (false, t),
    };
    let end = digits.bytes().position(|b| !b.is_ascii_digit()).unwrap_or(digits.len());
    if end == 0 {
        return None;
    }
    let mut v: i64 = 0;
    for b in digits[..end].bytes() {
        v = v.checked_mul(10)?.checked_add((b - b'0') as i64)?;
    }
    Some(if neg { -v } else { v })
}

/// `%.2f` (what cyfile writes for SCALE / RPROP) when that reads back as the same value,
/// otherwise the shortest exact decimal.
pub fn format_float(v: f64) -> String {
    let two = format!("{v:.2}");
    if two.parse::<f64>().ok() == Some(v) {
        two
    } else {
        format!("{v:?}")
    }
}

/// Bytes as Latin-1 characters (lossless; header text is ASCII in practice).
pub fn latin1_decode(b: &[u8]) -> String {
    b.iter().map(|&c| c as char).collect()
}

/// Inverse of [`latin1_decode`]; `None` if a character is above U+00FF.
pub fn latin1_encode(s: &str) -> Option<Vec<u8>> {
    s.chars().map(|c| u8::try_from(c as u32).ok()).collect()
}

/// C `ctime()` text (without the newline) of a Unix time, in UTC:
/// `Www Mmm dd hh:mm:ss yyyy`, the day padded with a space.
pub fn ctime_utc(t: i64) -> String {
    const WD: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MO: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let days = t.div_euclid(86_400);
    let secs = t.rem_euclid(86_400);
    // civil-from-days (H. Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{} {}{:3} {:02}:{:02}:{:02} {}",
        WD[days.rem_euclid(7) as usize],
        MO[(m - 1) as usize],
        d,
        secs / 3600,
        secs / 60 % 60,
        secs % 60,
        y
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atoi_like() {
        assert_eq!(parse_c_int(" 512"), Some(512));
        assert_eq!(parse_c_int("-3x"), Some(-3));
        assert_eq!(parse_c_int("abc"), None);
        assert_eq!(parse_c_int("99999999999999999999"), None);
    }

    #[test]
    fn ctime_matches_c() {
        assert_eq!(ctime_utc(0), "Thu Jan  1 00:00:00 1970");
        assert_eq!(ctime_utc(-18_000), "Wed Dec 31 19:00:00 1969");
        assert_eq!(ctime_utc(1_781_913_600), "Sat Jun 20 00:00:00 2026");
    }

    #[test]
    fn floats() {
        assert_eq!(format_float(100.0), "100.00");
        assert_eq!(format_float(33.333), "33.333");
    }
}
