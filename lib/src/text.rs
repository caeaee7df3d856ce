//! Text of the one-line messages: a leaf module the error, scenario and sweep layers all use.

/// Joins a possibly multi-line message into one line (parts separated by "; "), for the
/// one-line error messages of the command-line programs.
pub fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Why a number literal cannot be held as the value it writes, if it cannot: a nonzero literal
/// that parses to 0 (below the smallest positive double, about 4.9e-324, as `1e-400`) or a
/// finite one that parses to ±∞ (above about 1.8e308). Underscores between digits are allowed,
/// as in TOML. `None` for a literal that is not a number or is held (to rounding).
pub fn unrepresentable_number(literal: &str) -> Option<&'static str> {
    let literal = literal.trim();
    let value: f64 = literal.replace('_', "").parse().ok()?;
    let mantissa = literal.split(['e', 'E']).next().unwrap_or("");
    if value == 0.0 && mantissa.chars().any(|c| ('1'..='9').contains(&c)) {
        return Some("below the smallest positive number a double holds (about 4.9e-324): it would be read as 0");
    }
    let named_infinity = literal.trim_start_matches(['+', '-']).starts_with("inf");
    if value.is_infinite() && !named_infinity {
        return Some("above the largest number a double holds (about 1.8e308)");
    }
    None
}

/// The first number literal in `text` (a TOML document) that [`unrepresentable_number`]
/// rejects: its byte offset, the literal and the reason. Only literals with an exponent are
/// looked at (no other literal can underflow or overflow); a match inside a comment or a string
/// is returned too, and the caller keeps only the ones that lie on a value.
pub fn unrepresentable_literals(text: &str) -> impl Iterator<Item = (usize, &str, &'static str)> {
    let bytes = text.as_bytes();
    let is_number_char = |b: u8| b.is_ascii_digit() || matches!(b, b'.' | b'_' | b'+' | b'-');
    (0..bytes.len())
        .filter(move |&i| matches!(bytes[i], b'e' | b'E') && i > 0 && bytes[i - 1].is_ascii_digit())
        .filter_map(move |i| {
            let start = (0..i)
                .rev()
                .take_while(|&j| is_number_char(bytes[j]))
                .last()
                .unwrap_or(i);
            let mut end = i + 1;
            if end < bytes.len() && matches!(bytes[end], b'+' | b'-') {
                end += 1;
            }
            while end < bytes.len() && (bytes[end].is_ascii_digit() || bytes[end] == b'_') {
                end += 1;
            }
            let literal = &text[start..end];
            unrepresentable_number(literal).map(|why| (start, literal, why))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_a_double_cannot_hold_are_named() {
        assert!(unrepresentable_number("1e-400").is_some());
        assert!(unrepresentable_number("-2.5E-330").is_some());
        assert!(unrepresentable_number("1e400").is_some());
        assert!(unrepresentable_number("1_000e400").is_some());
        for held in [
            "0", "0.0", "0e-400", "1e-300", "4.9e-324", "1.7e308", "inf", "-inf", "nan", "x",
        ] {
            assert_eq!(unrepresentable_number(held), None, "{held}");
        }
        let text = "a = 1e-5 # 3e-999\nb = [0.0, 1.5e-400]\n";
        let found: Vec<_> = unrepresentable_literals(text)
            .map(|(i, l, _)| (i, l))
            .collect();
        assert_eq!(found, vec![(11, "3e-999"), (28, "1.5e-400")]);
    }
}
