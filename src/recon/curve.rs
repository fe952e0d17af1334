//! The training curve as a PNG (loss and PSNR against iterations and wall time) and the
//! speed-against-error plot of `riggs bench recon`, drawn with the rig's tiny plotter; axis
//! ranges written in a 3x5 pixel font.

use super::train::LogEntry;
use crate::io::IoError;
use crate::rig::plot::Canvas;
use std::path::Path;

const W: u32 = 400;
const H: u32 = 220;
const PAD: f64 = 30.0;

/// 3x5 glyphs of "0123456789.-" and the letters used in the labels, one row of 3 bits per line.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        's' => [0, 7, 4, 1, 7],
        'i' => [2, 0, 2, 2, 2],
        't' => [2, 7, 2, 2, 3],
        'd' => [1, 1, 7, 5, 7],
        'B' => [6, 5, 6, 5, 6],
        'L' => [4, 4, 4, 4, 7],
        _ => [0; 5],
    }
}

/// Writes `text` with its top-left corner at (x, y), 2 pixels per font pixel.
fn text(c: &mut Canvas, x: f64, y: f64, s: &str, col: [u8; 3]) {
    for (i, ch) in s.chars().enumerate() {
        for (r, bits) in glyph(ch).iter().enumerate() {
            for b in 0..3 {
                if bits >> (2 - b) & 1 == 1 {
                    let (px, py) = (x as i64 + (i as i64 * 4 + b) * 2, y as i64 + r as i64 * 2);
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        c.put(px + dx, py + dy, col);
                    }
                }
            }
        }
    }
}

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi - lo < 1e-12 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

/// One curve of a panel: ys against xs in one colour.
type Curve<'a> = (&'a [f64], &'a [f64], [u8; 3]);

/// One panel at canvas offset (ox, oy): every curve over one shared range, labelled.
fn panel(c: &mut Canvas, ox: f64, oy: f64, curves: &[Curve], label: &str, col: [u8; 3]) {
    let grey = [150, 150, 150];
    let (x0, x1) = range(curves.iter().flat_map(|k| k.0.iter().copied()));
    let (y0, y1) = range(curves.iter().flat_map(|k| k.1.iter().copied()));
    let (w, h) = (W as f64 - 2.0 * PAD, H as f64 - 2.0 * PAD);
    let at = |x: f64, y: f64| {
        (
            ox + PAD + (x - x0) / (x1 - x0) * w,
            oy + PAD + (1.0 - (y - y0) / (y1 - y0)) * h,
        )
    };
    c.line((ox + PAD, oy + PAD), (ox + PAD, oy + PAD + h), grey);
    c.line((ox + PAD, oy + PAD + h), (ox + PAD + w, oy + PAD + h), grey);
    for &(xs, ys, kc) in curves {
        let mut last: Option<(f64, f64)> = None;
        for (&x, &y) in xs.iter().zip(ys) {
            if !(x.is_finite() && y.is_finite()) {
                last = None;
                continue;
            }
            let p = at(x, y);
            match last {
                Some(q) => c.line(q, p, kc),
                None => c.dot(p.0, p.1, 1, kc),
            }
            last = Some(p);
        }
    }
    let dark = [40, 40, 40];
    text(c, ox + 2.0, oy + PAD - 4.0, &format!("{y1:.3}"), dark);
    text(c, ox + 2.0, oy + PAD + h - 4.0, &format!("{y0:.3}"), dark);
    text(c, ox + PAD, oy + PAD + h + 6.0, &format!("{x0:.0}"), dark);
    let hi = format!("{x1:.0}");
    text(
        c,
        ox + PAD + w - 8.0 * hi.len() as f64,
        oy + PAD + h + 6.0,
        &hi,
        dark,
    );
    text(c, ox + PAD + 6.0, oy + 8.0, label, col);
}

/// Writes the four panels (loss and PSNR against iterations and seconds) to `path`.
pub fn plot_training(log: &[LogEntry], path: &Path) -> Result<(), IoError> {
    if log.is_empty() {
        return Err(IoError::format(
            path,
            "training log",
            "no entries to plot".to_string(),
        ));
    }
    let it: Vec<f64> = log.iter().map(|e| e.iteration as f64).collect();
    let sec: Vec<f64> = log.iter().map(|e| e.seconds).collect();
    let loss: Vec<f64> = log.iter().map(|e| e.loss).collect();
    let psnr: Vec<f64> = log.iter().map(|e| e.psnr).collect();
    let mut c = Canvas::new(2 * W, 2 * H);
    let (red, blue) = ([200, 40, 40], [40, 80, 200]);
    panel(&mut c, 0.0, 0.0, &[(&it, &loss, red)], "L - it", red);
    panel(&mut c, W as f64, 0.0, &[(&sec, &loss, red)], "L - s", red);
    panel(
        &mut c,
        0.0,
        H as f64,
        &[(&it, &psnr, blue)],
        "dB - it",
        blue,
    );
    panel(
        &mut c,
        W as f64,
        H as f64,
        &[(&sec, &psnr, blue)],
        "dB - s",
        blue,
    );
    c.save(path)
}

/// Colours of the speed-against-error curves and their names, in the order of the series.
pub const SERIES_COLOURS: [([u8; 3], &str); 4] = [
    ([200, 40, 40], "red"),
    ([40, 80, 200], "blue"),
    ([30, 150, 60], "green"),
    ([150, 60, 170], "purple"),
];

/// One preset's test PSNR over a run: (iteration, training seconds, dB) per evaluation.
pub type SpeedSeries = Vec<(usize, f64, f64)>;

/// Writes test PSNR against iterations (left) and training seconds (right), one curve per
/// series in [`SERIES_COLOURS`] order, to `path`.
pub fn plot_speed_error(series: &[SpeedSeries], path: &Path) -> Result<(), IoError> {
    if series.iter().all(|s| s.is_empty()) {
        return Err(IoError::format(
            path,
            "speed against error",
            "no evaluations to plot".to_string(),
        ));
    }
    let cols: Vec<[Vec<f64>; 3]> = series
        .iter()
        .map(|s| {
            [
                s.iter().map(|p| p.0 as f64).collect(),
                s.iter().map(|p| p.1).collect(),
                s.iter().map(|p| p.2).collect(),
            ]
        })
        .collect();
    let colour = |i: usize| SERIES_COLOURS[i % SERIES_COLOURS.len()].0;
    let by_it: Vec<Curve> = cols
        .iter()
        .enumerate()
        .map(|(i, c)| (c[0].as_slice(), c[2].as_slice(), colour(i)))
        .collect();
    let by_s: Vec<Curve> = cols
        .iter()
        .enumerate()
        .map(|(i, c)| (c[1].as_slice(), c[2].as_slice(), colour(i)))
        .collect();
    let dark = [40, 40, 40];
    let mut c = Canvas::new(2 * W, H);
    panel(&mut c, 0.0, 0.0, &by_it, "dB - it", dark);
    panel(&mut c, W as f64, 0.0, &by_s, "dB - s", dark);
    c.save(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(i: usize) -> LogEntry {
        LogEntry {
            iteration: i * 10,
            seconds: i as f64 * 0.5,
            loss: 1.0 / (1.0 + i as f64),
            psnr: 10.0 + i as f64,
            gaussians: 100,
        }
    }

    #[test]
    fn writes_a_png_with_curves() {
        let dir = std::env::temp_dir().join(format!("riggs-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("training.png");
        let log: Vec<LogEntry> = (0..20).map(entry).collect();
        plot_training(&log, &p).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (2 * W, 2 * H));
        // Red (loss) and blue (PSNR) curves were drawn.
        let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
        assert!(has([200, 40, 40]) && has([40, 80, 200]));
        // One entry (a flat range) still plots; none is an error naming the file.
        plot_training(&log[..1], &p).unwrap();
        let e = plot_training(&[], &p).unwrap_err().to_string();
        assert!(e.contains("training.png"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn speed_plot_draws_one_colour_per_series() {
        let dir = std::env::temp_dir().join(format!("riggs-speed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("speed.png");
        let a: SpeedSeries = (1..6)
            .map(|i| (i * 100, i as f64, 20.0 + i as f64))
            .collect();
        let b: SpeedSeries = (1..4)
            .map(|i| (i * 300, 4.0 * i as f64, 22.0 + i as f64))
            .collect();
        plot_speed_error(&[a.clone(), b], &p).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (2 * W, H));
        let has = |c: [u8; 3]| img.pixels().any(|p| p.0 == c);
        assert!(has(SERIES_COLOURS[0].0) && has(SERIES_COLOURS[1].0));
        assert!(!has(SERIES_COLOURS[2].0), "only two series were given");
        plot_speed_error(&[a], &p).unwrap();
        let e = plot_speed_error(&[Vec::new()], &p).unwrap_err().to_string();
        assert!(e.contains("speed.png"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
