//! Lays a [`View`] out with ratatui: a bordered block with the title, the wheel table and the
//! lines under it. No state, no I/O: the same function draws to a terminal and to ratatui's
//! `TestBackend` in the tests.

use super::View;
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table};

/// Widths of the wheel table's columns (characters).
const WIDTHS: [u16; 9] = [5, 11, 6, 7, 6, 8, 10, 4, 5];

/// Rows the view needs: border, header, four wheels, a gap, the lines, border.
pub fn height(v: &View) -> u16 {
    2 + 1 + 4 + 1 + v.lines.len() as u16
}

/// Draws `v` over the whole frame.
pub fn draw(f: &mut ratatui::Frame, v: &View) {
    let area = f.area();
    let border = if v.stale { Color::Yellow } else { Color::Reset };
    let block = Block::default()
        .borders(Borders::ALL)
        .border_style(Style::default().fg(border))
        .title(v.title.as_str());
    let inner = block.inner(area);
    f.render_widget(block, area);
    let [table_area, lines_area] =
        Layout::vertical([Constraint::Length(6), Constraint::Min(0)]).areas(inner);
    let header = Row::new(v.header.iter().map(String::as_str))
        .style(Style::default().add_modifier(Modifier::BOLD));
    let rows = v.wheels.iter().map(|w| {
        let state_style = match w.get(1).map(String::as_str) {
            Some("CONTROLLING") => Style::default().fg(Color::Green),
            Some("DEGRADED") => Style::default().fg(Color::Red),
            _ => Style::default(),
        };
        let cells: Vec<ratatui::widgets::Cell> = w
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let cell = ratatui::widgets::Cell::from(c.as_str());
                if i == 1 {
                    cell.style(state_style)
                } else {
                    cell
                }
            })
            .collect();
        Row::new(cells)
    });
    let table = Table::new(rows, WIDTHS.map(Constraint::Length))
        .header(header)
        .column_spacing(1);
    f.render_widget(table, table_area);
    let text: Vec<Line> = v.lines.iter().map(|l| Line::from(l.as_str())).collect();
    f.render_widget(Paragraph::new(text), lines_area);
}

/// Renders `v` into a `width` x [`height`] buffer and returns its rows as text (trailing blanks
/// trimmed): what `absd monitor --capture FILE --at T` prints and what the tests read.
pub fn to_text(v: &View, width: u16) -> Vec<String> {
    use ratatui::backend::TestBackend;
    let mut term = match ratatui::Terminal::new(TestBackend::new(width, height(v))) {
        Ok(t) => t,
        Err(_) => return Vec::new(),
    };
    if term.draw(|f| draw(f, v)).is_err() {
        return Vec::new();
    }
    let buf = term.backend().buffer();
    let area = buf.area;
    (0..area.height)
        .map(|y| {
            let mut s = String::new();
            for x in 0..area.width {
                s.push_str(buf[(x, y)].symbol());
            }
            s.trim_end().to_string()
        })
        .collect()
}
