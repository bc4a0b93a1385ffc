//! Positions in configuration files: every configuration error names file, line and column.

/// 1-based line and column of a byte offset in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |p| before.len() - p - 1)
        + 1;
    (line, column)
}

/// The position of the value at `path` (table keys, or array indices as decimal strings) in the
/// TOML `text`, or of the deepest table on the path that exists.
pub fn locate(text: &str, path: &[&str]) -> (usize, usize) {
    let Ok(root) = toml::de::DeTable::parse(text) else {
        return (1, 1);
    };
    let mut span = 0..0;
    let mut table = Some(root.get_ref());
    let mut value: Option<&toml::de::DeValue<'_>> = None;
    for key in path {
        let next = match (table, value) {
            (Some(t), _) => t
                .iter()
                .find(|(k, _)| k.get_ref().as_ref() == *key)
                .map(|(_, v)| v),
            (None, Some(v)) => match key.parse::<usize>() {
                Ok(i) => v.get(i),
                Err(_) => v.get(*key),
            },
            (None, None) => None,
        };
        let Some(next) = next else { break };
        span = next.span();
        value = Some(next.get_ref());
        table = match next.get_ref() {
            toml::de::DeValue::Table(t) => Some(t),
            _ => None,
        };
    }
    line_col(text, span.start)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locates_nested_keys_and_array_items() {
        let text = "a = 1\n[axes.pitch]\nmin_deg = -85.0\nlist = [1, 2, 3]\n";
        assert_eq!(locate(text, &["a"]), (1, 5));
        assert_eq!(locate(text, &["axes", "pitch", "min_deg"]), (3, 11));
        assert_eq!(locate(text, &["axes", "pitch", "list", "2"]), (4, 15));
        // A missing key points at the deepest table found.
        let (line, _) = locate(text, &["axes", "pitch", "nope"]);
        assert!(line >= 2);
    }

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }
}
