//! Plain aligned text tables for the terminal.

/// Formats rows under headers with columns padded to their widest cell. Columns whose cells
/// all look numeric are right-aligned.
pub fn render(headers: &[&str], rows: &[Vec<String>]) -> String {
    let n = headers.len();
    let mut width: Vec<usize> = headers.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (i, c) in r.iter().enumerate().take(n) {
            width[i] = width[i].max(c.chars().count());
        }
    }
    let numeric: Vec<bool> = (0..n)
        .map(|i| {
            rows.iter().all(|r| {
                r.get(i).is_none_or(|c| {
                    c.is_empty()
                        || c == "-"
                        || c.parse::<f64>().is_ok()
                        || c == "inf"
                        || c == "-inf"
                })
            })
        })
        .collect();
    let mut out = String::new();
    let line = |cells: Vec<&str>, out: &mut String| {
        let mut parts = Vec::with_capacity(n);
        for (i, c) in cells.iter().enumerate() {
            let pad = width[i].saturating_sub(c.chars().count());
            if numeric[i] {
                parts.push(format!("{}{}", " ".repeat(pad), c));
            } else {
                parts.push(format!("{}{}", c, " ".repeat(pad)));
            }
        }
        out.push_str(parts.join("  ").trim_end());
        out.push('\n');
    };
    line(headers.to_vec(), &mut out);
    let rule: Vec<String> = width.iter().map(|w| "-".repeat(*w)).collect();
    line(rule.iter().map(String::as_str).collect(), &mut out);
    for r in rows {
        line(
            (0..n)
                .map(|i| r.get(i).map_or("", String::as_str))
                .collect(),
            &mut out,
        );
    }
    out
}

/// A number with `digits` decimals; `inf`/`-inf` for infinities.
pub fn num(v: f64, digits: usize) -> String {
    if v.is_infinite() {
        if v > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        let s = format!("{v:.digits$}");
        // No "-0.000": a value that rounds to zero prints as zero.
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_align() {
        let t = render(
            &["name", "value"],
            &[
                vec!["a".into(), "1.5".into()],
                vec!["longer".into(), "-20.25".into()],
            ],
        );
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "name     value");
        assert_eq!(lines[2], "a          1.5");
        assert_eq!(lines[3], "longer  -20.25");
        assert_eq!(num(-1e-9, 3), "0.000");
        assert_eq!(num(-0.5, 1), "-0.5");
    }
}
