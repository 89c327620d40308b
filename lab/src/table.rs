//! One table model for the lab's outputs: a header and rows of cells, drawn
//! as aligned text for the terminal or as a Markdown table for a report
//! folder, so the two renderings of a table are made from the same rows.

/// A table: the first column left-aligned (names), the others right-aligned (numbers).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new(header: &[&str]) -> Self {
        Self { header: header.iter().map(|h| h.to_string()).collect(), rows: Vec::new() }
    }

    /// A row; missing cells are empty, extra cells are an error of the caller.
    pub fn row(&mut self, cells: Vec<String>) {
        debug_assert!(cells.len() <= self.header.len(), "{} cells for {} columns", cells.len(), self.header.len());
        self.rows.push(cells);
    }

    fn cell(&self, r: usize, c: usize) -> &str {
        self.rows[r].get(c).map_or("", String::as_str)
    }

    /// Aligned text, each line starting with `indent`; columns two spaces apart.
    pub fn text(&self, indent: &str) -> String {
        let width = |c: usize| {
            (0..self.rows.len()).map(|r| self.cell(r, c).chars().count()).chain([self.header[c].chars().count()]).max().unwrap_or(0)
        };
        let widths: Vec<usize> = (0..self.header.len()).map(width).collect();
        let line = |cells: &mut dyn Iterator<Item = &str>| {
            let mut s = String::from(indent);
            for (c, cell) in cells.enumerate() {
                let pad = widths[c].saturating_sub(cell.chars().count());
                if c == 0 {
                    s += cell;
                    s += &" ".repeat(pad);
                } else {
                    s += "  ";
                    s += &" ".repeat(pad);
                    s += cell;
                }
            }
            s.trim_end().to_string() + "\n"
        };
        let mut out = line(&mut self.header.iter().map(String::as_str));
        for r in 0..self.rows.len() {
            out += &line(&mut (0..self.header.len()).map(|c| self.cell(r, c)));
        }
        out
    }

    /// A Markdown table (cells with `|` escaped).
    pub fn markdown(&self) -> String {
        let esc = |s: &str| s.replace('|', "\\|");
        let mut out = format!("| {} |\n", self.header.iter().map(|h| esc(h)).collect::<Vec<_>>().join(" | "));
        out += &format!("|{}\n", "---|".repeat(self.header.len()));
        for r in 0..self.rows.len() {
            out += &format!("| {} |\n", (0..self.header.len()).map(|c| esc(self.cell(r, c))).collect::<Vec<_>>().join(" | "));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_markdown_hold_the_same_cells() {
        let mut t = Table::new(&["phase", "τ_i [Nm]", "a|b"]);
        t.row(vec!["LR".into(), "-1.00 ± 0.90".into(), "x".into()]);
        t.row(vec!["TSW".into(), "0.15".into()]);
        let text = t.text("  ");
        assert_eq!(
            text, "  phase      τ_i [Nm]  a|b\n  LR     -1.00 ± 0.90    x\n  TSW            0.15\n",
            "names left, numbers right, two spaces apart"
        );
        let md = t.markdown();
        assert_eq!(md, "| phase | τ_i [Nm] | a\\|b |\n|---|---|---|\n| LR | -1.00 ± 0.90 | x |\n| TSW | 0.15 |  |\n");
    }
}
