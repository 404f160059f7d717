//! The one writer of the project's tables: a head and rows of cells, rendered as Markdown (the
//! tables the commands print and commit) or CSV.

/// A table that renders as Markdown and CSV.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Table {
    pub head: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Markdown: columns from this one on are right-aligned (numbers); none: all left.
    right_from: Option<usize>,
}

impl Table {
    pub fn new(head: &[&str]) -> Self {
        Self::with_head(head.iter().map(|s| s.to_string()).collect())
    }

    pub fn with_head(head: Vec<String>) -> Self {
        Self {
            head,
            rows: Vec::new(),
            right_from: None,
        }
    }

    /// Right-aligns the columns from `column` on in Markdown.
    pub fn right_aligned_from(mut self, column: usize) -> Self {
        self.right_from = Some(column);
        self
    }

    pub fn push(&mut self, row: Vec<String>) {
        self.rows.push(row);
    }

    pub fn markdown(&self) -> String {
        let mut out = self.markdown_head();
        for r in &self.rows {
            out.push_str(&Self::markdown_row(r));
        }
        out
    }

    /// The head and its rule: for a command that prints rows as they are measured.
    pub fn markdown_head(&self) -> String {
        let mut out = Self::markdown_row(&self.head);
        out.push('|');
        for i in 0..self.head.len() {
            let right = self.right_from.is_some_and(|from| i >= from);
            out.push_str(if right { "---:|" } else { "---|" });
        }
        out.push('\n');
        out
    }

    /// One row, as [`Table::markdown`] writes it.
    pub fn markdown_row(cells: &[String]) -> String {
        format!("| {} |\n", cells.join(" | "))
    }

    /// RFC 4180: a cell with a comma or a quote is quoted, its quotes doubled.
    pub fn csv(&self) -> String {
        let line = |cells: &[String]| {
            cells
                .iter()
                .map(|c| {
                    if c.contains([',', '"']) {
                        format!("\"{}\"", c.replace('"', "\"\""))
                    } else {
                        c.clone()
                    }
                })
                .collect::<Vec<_>>()
                .join(",")
        };
        let mut out = line(&self.head);
        out.push('\n');
        for r in &self.rows {
            out.push_str(&line(r));
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_markdown_with_alignment_and_quoted_csv() {
        let mut t = Table::new(&["name", "value"]);
        t.push(vec!["a, b".into(), "1".into()]);
        assert_eq!(t.markdown(), "| name | value |\n|---|---|\n| a, b | 1 |\n");
        assert_eq!(t.csv(), "name,value\n\"a, b\",1\n");
        let t = t.right_aligned_from(1);
        assert_eq!(t.markdown(), "| name | value |\n|---|---:|\n| a, b | 1 |\n");
    }
}
