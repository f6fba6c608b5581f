//! `coordinator report DIR` on real runs: every figure kind is drawn as a PNG of the expected
//! size with real content and as a well-formed SVG, `report.md` links all of them with the
//! run's parameters, figures that do not apply are said to be skipped, log axes say when they
//! clamp, and a scenario that does not match the run is refused.

use dptco_tests::*;
use std::path::{Path, PathBuf};
use std::process::Output;

/// File stem and PNG/SVG size of every figure kind.
const POSITIONS: (&str, (u32, u32)) = ("fig2-positions", (900, 780));
const RESIDUAL: (&str, (u32, u32)) = ("fig3-generator-residual", (960, 600));
const TRACKING: (&str, (u32, u32)) = ("fig4-tracking-errors", (960, 600));
const ADAPTIVE: (&str, (u32, u32)) = ("fig5-adaptive-states", (960, 880));
const GENERATOR: (&str, (u32, u32)) = ("generator-error", (1280, 560));

fn report(args: &[&str]) -> Output {
    let mut all = vec!["report"];
    all.extend_from_slice(args);
    coordinator(&all)
}

/// Width and height from the IHDR chunk, after checking the PNG signature.
fn png_ihdr(bytes: &[u8]) -> (u32, u32) {
    assert!(bytes.len() > 33, "too short for a PNG");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "no PNG signature");
    assert_eq!(&bytes[8..12], &13u32.to_be_bytes(), "IHDR length");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk is not IHDR");
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// Decode a PNG fully; returns its size and how many pixels are not white and how many
/// are strongly coloured (a curve, not grey text or grid).
fn png_content(path: &Path) -> ((u32, u32), usize, usize) {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("open PNG"),
    ));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    let px = &buf[..info.buffer_size()];
    let (mut ink, mut colour) = (0, 0);
    for p in px.chunks_exact(3) {
        if p != [255, 255, 255] {
            ink += 1;
        }
        let (max, min) = (*p.iter().max().unwrap(), *p.iter().min().unwrap());
        if max - min > 80 {
            colour += 1;
        }
    }
    ((info.width, info.height), ink, colour)
}

/// A small well-formedness check: balanced, properly nested tags, one root `<svg>` element,
/// no stray `<` or unescaped `&` in text. Returns the root's start tag.
fn check_xml(text: &str) -> String {
    let mut stack: Vec<String> = Vec::new();
    let mut root = None;
    let mut rest = text.trim();
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix('<') {
            let end = after.find('>').expect("unclosed tag");
            let tag = &after[..end];
            rest = &after[end + 1..];
            if tag.starts_with('?') || tag.starts_with('!') {
                continue;
            }
            if let Some(name) = tag.strip_prefix('/') {
                let open = stack.pop().expect("closing tag without opening tag");
                assert_eq!(open, name.trim(), "mis-nested tags");
            } else {
                let name = tag
                    .split(|c: char| c.is_whitespace() || c == '/')
                    .next()
                    .unwrap()
                    .to_string();
                assert!(!name.is_empty(), "empty tag name");
                if stack.is_empty() {
                    assert!(root.is_none(), "second root element <{name}>");
                    root = Some(tag.to_string());
                }
                if !tag.ends_with('/') {
                    stack.push(name);
                }
            }
        } else {
            let end = rest.find('<').unwrap_or(rest.len());
            let chars = &rest[..end];
            for (i, _) in chars.match_indices('&') {
                let entity = &chars[i..];
                assert!(
                    entity.find(';').is_some_and(|j| j > 1 && j < 10),
                    "unescaped & in text: {chars}"
                );
            }
            assert!(
                !stack.is_empty() || chars.trim().is_empty(),
                "text outside the root element: {chars}"
            );
            rest = &rest[end..];
        }
    }
    assert!(stack.is_empty(), "unclosed elements: {stack:?}");
    root.expect("no root element")
}

/// Check both files of one figure: PNG of the given size with content, SVG well formed with
/// that size; returns the SVG text.
fn check_figure(dir: &Path, (stem, size): (&str, (u32, u32))) -> String {
    let png_path = dir.join(format!("{stem}.png"));
    let svg_path = dir.join(format!("{stem}.svg"));
    let bytes = std::fs::read(&png_path).unwrap_or_else(|e| panic!("{stem}.png: {e}"));
    assert_eq!(png_ihdr(&bytes), size, "{stem}.png size");
    let (decoded, ink, colour) = png_content(&png_path);
    assert_eq!(decoded, size);
    let area = (size.0 * size.1) as usize;
    assert!(
        ink > area / 100,
        "{stem}.png is nearly blank ({ink} pixels drawn)"
    );
    assert!(ink < area / 2, "{stem}.png is mostly ink ({ink} pixels)");
    assert!(
        colour > 500,
        "{stem}.png has no coloured curves ({colour} pixels)"
    );
    let svg = std::fs::read_to_string(&svg_path).unwrap_or_else(|e| panic!("{stem}.svg: {e}"));
    let root = check_xml(&svg);
    assert!(
        root.starts_with("svg "),
        "root element is not <svg>: {root}"
    );
    assert!(
        root.contains(&format!("width=\"{}\"", size.0))
            && root.contains(&format!("height=\"{}\"", size.1)),
        "{stem}.svg size: {root}"
    );
    assert!(svg.trim_end().ends_with("</svg>"));
    svg
}

fn absent(dir: &Path, stem: &str) {
    for ext in ["png", "svg"] {
        assert!(
            !dir.join(format!("{stem}.{ext}")).exists(),
            "{stem}.{ext} should not be drawn"
        );
    }
}

fn markdown(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("report.md")).expect("report.md")
}

fn links(md: &str, stem: &str) {
    for ext in ["png", "svg"] {
        assert!(
            md.contains(&format!("]({stem}.{ext})")),
            "report.md does not link {stem}.{ext}"
        );
    }
    assert!(
        md.lines()
            .any(|l| l.starts_with("![") && l.ends_with(&format!("]({stem}.png)"))),
        "report.md does not embed {stem}.png"
    );
}

fn example1(name: &str) -> PathBuf {
    let out = scratch(name);
    simulate(&scenario("paper-example1"), &out, &["--eps", "1e-3"]);
    out
}

#[test]
fn example1_report_draws_figures_2_to_4_and_the_generator_error() {
    let out = example1("report-ex1");
    // No --scenario: the scenario directory recorded in summary.json is used.
    let o = report(&[out.to_str().unwrap()]);
    assert!(o.status.success(), "report failed: {}", stderr_of(&o));
    let text = stdout_of(&o);
    for col in ["agent", "final output", "target", "error", "peak |u|"] {
        assert!(text.contains(col), "table has no `{col}` column:\n{text}");
    }
    let rows = text
        .lines()
        .filter(|l| {
            l.trim_start()
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit())
        })
        .count();
    assert_eq!(rows, 6, "one table row per agent:\n{text}");
    assert!(text.contains("warning: eq. (par_alpha)"), "{text}");

    let dir = out.join("report");
    assert!(text.contains(dir.join("report.md").to_str().unwrap()));
    let fig2 = check_figure(&dir, POSITIONS);
    for label in [
        "agent 1",
        "agent 6",
        "initial position",
        "final position",
        "heat source d*",
        "target formation z* + ω_i",
    ] {
        assert!(fig2.contains(label), "Fig. 2 legend lacks `{label}`");
    }
    let fig3 = check_figure(&dir, RESIDUAL);
    assert!(fig3.contains("‖e_r(t)‖") && fig3.contains("de_r/dt") && fig3.contains("t = T"));
    let fig4 = check_figure(&dir, TRACKING);
    assert!(fig4.contains("agent 3") && fig4.contains("t = T"));
    let gen = check_figure(&dir, GENERATOR);
    assert!(gen.contains("against T − t, log-log") && gen.contains("10⁻³"));
    absent(&dir, ADAPTIVE.0);

    let md = markdown(&dir);
    for stem in [POSITIONS.0, RESIDUAL.0, TRACKING.0, GENERATOR.0] {
        links(&md, stem);
    }
    assert!(md.contains("Not drawn: no agent has a Section VI adaptive controller"));
    // Captions are prose: no run of spaces (the tick-timing caption once had them).
    links(&md, "tick-timing");
    let spaced = md.lines().find(|l| l.contains("  "));
    assert!(
        spaced.is_none(),
        "report.md has a run of spaces: {spaced:?}"
    );
    let s = summary(&out);
    for needle in [
        "paper-example1".to_string(),
        "`ring6`".into(),
        format!("{:.6}", s["lambda_2"].as_f64().unwrap()),
        format!("{:.6}", s["lambda_n"].as_f64().unwrap()),
        "`10 mu`".into(),
        "`exp(1 mu)`".into(),
        format!("| end t_end | {} s", s["t_end"]),
        format!("| ticks | {} of", s["ticks"]),
        format!("| rounds | {} ", s["rounds"]),
        "| wall time |".into(),
        "eq. (par_alpha) fails".into(),
        "| 6 | [".into(),
    ] {
        assert!(md.contains(&needle), "report.md lacks `{needle}`");
    }
}

#[test]
fn example2_report_draws_the_adaptive_states() {
    let out = scratch("report-ex2");
    let sc = scenario("paper-example2");
    simulate(&sc, &out, &["--eps", "1e-2"]);
    let o = report(&["--scenario", sc.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(o.status.success(), "report failed: {}", stderr_of(&o));
    let dir = out.join("report");
    let fig5 = check_figure(&dir, ADAPTIVE);
    for label in ["θ_hat(t)", "‖x2(t)‖", "‖x3(t)‖", "agent 1", "log scale"] {
        assert!(fig5.contains(label), "Fig. 5 lacks `{label}`");
    }
    let fig2 = check_figure(&dir, POSITIONS);
    assert!(fig2.contains("optimum z*") && !fig2.contains("heat source"));
    for fig in [RESIDUAL, TRACKING, GENERATOR] {
        check_figure(&dir, fig);
    }
    let md = markdown(&dir);
    for stem in [POSITIONS.0, RESIDUAL.0, TRACKING.0, ADAPTIVE.0, GENERATOR.0] {
        links(&md, stem);
    }
    assert!(md.contains("`10 mu^1.5`"), "α(μ) of Example 2");
    assert!(md.contains("(eps = 1e-2;"), "the run's --eps is reported");
    assert!(!md.contains("Not drawn"));
}

#[test]
fn exact_zeros_on_a_log_axis_are_clamped_and_said_so() {
    let out = example1("report-zero");
    // Make agent 1's last output exactly its target: its tracking error is 0.
    let s = summary(&out);
    let target: Vec<f64> = s["per_agent"][0]["target"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let path = out.join("agent-1.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let (c1, c2) = (
        header.iter().position(|c| *c == "y1").unwrap(),
        header.iter().position(|c| *c == "y2").unwrap(),
    );
    let last = lines.len() - 1;
    let mut cells: Vec<String> = lines[last].split(',').map(str::to_string).collect();
    cells[c1] = format!("{:?}", target[0]);
    cells[c2] = format!("{:?}", target[1]);
    lines[last] = cells.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();

    let o = report(&[out.to_str().unwrap()]);
    assert!(o.status.success(), "report failed: {}", stderr_of(&o));
    let dir = out.join("report");
    let fig4 = check_figure(&dir, TRACKING);
    assert!(
        fig4.contains("exact zeros included"),
        "Fig. 4 does not say that it clamps the zero"
    );
    let md = markdown(&dir);
    let caption = md
        .lines()
        .find(|l| l.starts_with("Tracking error"))
        .expect("Fig. 4 caption");
    assert!(caption.contains("Note: values below") && caption.contains("exact zeros"));
}

#[test]
fn a_scenario_that_does_not_match_the_run_is_refused() {
    let out = example1("report-mismatch");
    let other = scenario("paper-example2");
    let o = report(&["--scenario", other.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        stderr_of(&o).contains("does not match the run"),
        "{}",
        stderr_of(&o)
    );
    assert!(!out.join("report").join("report.md").exists());
}

#[test]
fn without_a_recorded_scenario_directory_report_asks_for_one() {
    let out = example1("report-unrecorded");
    let path = out.join("summary.json");
    let mut s = summary(&out);
    s.as_object_mut().unwrap().remove("scenario_dir");
    std::fs::write(&path, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    let o = report(&[out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        stderr_of(&o).contains("pass --scenario DIR"),
        "{}",
        stderr_of(&o)
    );
    // Naming it works.
    let sc = scenario("paper-example1");
    let o = report(&["--scenario", sc.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(o.status.success(), "report failed: {}", stderr_of(&o));
    assert!(out.join("report").join("report.md").exists());
}

#[test]
#[should_panic(expected = "mis-nested tags")]
fn the_xml_check_rejects_mis_nested_tags() {
    check_xml("<svg width=\"1\"><g><text>a</g></text></svg>");
}

#[test]
#[should_panic(expected = "unclosed elements")]
fn the_xml_check_rejects_a_truncated_file() {
    check_xml("<svg width=\"1\"><g><line/>");
}

#[test]
#[should_panic(expected = "no PNG signature")]
fn the_png_check_rejects_other_files() {
    png_ihdr(b"<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"1\"></svg>");
}

/// A data run: the training loss and accuracy figures for every agent and the consensus, and
/// the coefficient table next to scikit-learn's committed fit; a formula run skips both.
#[test]
fn a_data_run_draws_its_training_loss_and_accuracy_and_tables_its_coefficients() {
    let out = scratch("report-data");
    simulate(&scenario("breast-cancer-ring6"), &out, &[]);
    let o = coordinator(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = out.join("report");
    let loss = check_figure(&dir, ("training-loss", (960, 600)));
    let quality = check_figure(&dir, ("model-quality", (960, 600)));
    for svg in [&loss, &quality] {
        for label in ["agent 1", "agent 6", "consensus", "t = T"] {
            assert!(svg.contains(label), "a data figure lacks `{label}`");
        }
    }
    assert!(quality.contains("Training accuracy"));
    let md = markdown(&dir);
    links(&md, "training-loss");
    links(&md, "model-quality");
    assert!(md.contains("## Coefficients"));
    assert!(md.contains("| coordinate | run | z* | scikit-learn | run − scikit-learn |"));
    for name in [
        "| mean radius |",
        "| worst fractal dimension |",
        "| intercept |",
    ] {
        assert!(md.contains(name), "the table lacks {name}");
    }
    // The table's closing line gives the relative distance to scikit-learn's fit.
    let line = md
        .lines()
        .find(|l| l.contains("‖run − scikit-learn‖ / ‖scikit-learn‖ = "))
        .expect("distance line");
    let value: f64 = line
        .split("‖run − scikit-learn‖ / ‖scikit-learn‖ = ")
        .nth(1)
        .unwrap()
        .split(';')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(value < 1e-6, "{line}");

    let formula = example1("report-formula");
    let o = coordinator(&["report", formula.to_str().unwrap()]);
    assert!(o.status.success());
    let dir = formula.join("report");
    absent(&dir, "training-loss");
    absent(&dir, "model-quality");
    let md = markdown(&dir);
    assert!(!md.contains("## Coefficients"));
    assert!(!md.contains("Training loss") && !md.contains("Accuracy or residual"));
}
