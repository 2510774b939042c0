//! Where a key is written in the file, so a refused value can be reported
//! at its line like a syntax error is.

/// The 1-based line of `key` (`table.name`, or `table` alone) in `text`: the
/// key's own line when it is written, else its table's header, else None.
pub(crate) fn line_of(text: &str, key: &str) -> Option<usize> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut parts = key.split('.');
    let table_name = parts.next()?;
    let name = parts.next();
    let root = doc.as_table();
    let (table_key, item) = root.get_key_value(table_name)?;
    let span = name
        .and_then(|n| item.as_table_like()?.get_key_value(n))
        .and_then(|(k, _)| k.span())
        .or_else(|| item.as_table().and_then(|t| t.span()))
        .or_else(|| table_key.span())?;
    let offset = span.start.min(text.len());
    Some(text.as_bytes()[..offset].iter().filter(|&&b| b == b'\n').count() + 1)
}

#[cfg(test)]
mod tests {
    use super::line_of;

    #[test]
    fn keys_are_found_on_their_line_or_their_tables() {
        let text = "# rig\n[camera]\nwidth = 640\n\n[optics]\nna = 0.1\num_per_px = -2.0\n";
        assert_eq!(line_of(text, "optics.um_per_px"), Some(7));
        assert_eq!(line_of(text, "camera.width"), Some(3));
        assert_eq!(
            line_of(text, "optics.magnification"),
            Some(5),
            "left out: its table"
        );
        assert_eq!(line_of(text, "stage.kind"), None, "no such table");
        assert_eq!(line_of("[servo\n", "servo.x"), None, "not TOML");
    }
}
