//! `siroh report` and `siroh bench --html` as a reader meets them: the page is loaded in a real
//! headless browser (Debian's `chromium`), which must show the page script's "report ok" line
//! (written on load, replaced by "report error: ..." on any script error), no console error and
//! no blocked fetch (the page's Content-Security-Policy forbids every network load, so a fetch
//! would be a console error), and the expected rows: the paper table's scene, the per-distribution
//! rows of every tree and the A/A control, the device, the command, three inline charts and the
//! render preview and cost heat map as data URIs.
//!
//! Skips (with a message) only when `chromium` is absent and `SIROH_REQUIRE_BROWSER` is unset;
//! `make test` installs chromium (scripts/install-deps.sh).

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "support/cli.rs"]
mod cli;
use cli::{ok, siroh};

fn tmp(name: &str) -> PathBuf {
    cli::tmp_in("cli-report", name)
}

/// The browser, or None (after saying why) when the test may skip.
fn chromium() -> Option<&'static str> {
    let found = Command::new("chromium")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if found {
        return Some("chromium");
    }
    assert!(
        std::env::var_os("SIROH_REQUIRE_BROWSER").is_none(),
        "SIROH_REQUIRE_BROWSER is set but `chromium` is not installed (scripts/install-deps.sh)"
    );
    eprintln!("SKIPPED: `chromium` not found; install it (scripts/install-deps.sh) to check the HTML report in a browser");
    None
}

/// The DOM after load, and the browser's log (console messages included).
fn load(browser: &str, page: &Path) -> (String, String) {
    let profile = tmp("profile");
    let out = Command::new("timeout")
        .args([
            "25",
            browser,
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--no-first-run",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--enable-logging=stderr", "--v=0", "--dump-dom"])
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("run chromium");
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "chromium failed: {log}");
    (String::from_utf8_lossy(&out.stdout).into_owned(), log)
}

fn check_page(browser: &str, page: &Path, images: usize) -> String {
    let (dom, log) = load(browser, page);
    assert!(
        dom.contains("<p id=\"report-status\">report ok: "),
        "the page script did not report ok:\n{dom}\n{log}"
    );
    // The page itself logs nothing: any console line is an error or a blocked load.
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "console messages: {console:#?}");
    assert!(dom.matches("<svg").count() >= 3, "three inline charts");
    assert_eq!(
        dom.matches("src=\"data:image/png;base64,").count(),
        images,
        "{page:?}"
    );
    assert!(
        !dom.contains("http://") || !dom.contains("src=\"http"),
        "nothing fetched"
    );
    dom
}

#[test]
fn report_page_loads_in_a_headless_browser_with_the_expected_rows() {
    let Some(browser) = chromium() else { return };
    let json = tmp("bench.json");
    let html = tmp("bench.html");
    ok(&siroh(&[
        "bench",
        "room",
        "--rays",
        "primary,shadow",
        "--frames",
        "2",
        "--size",
        "32x32",
        "--max-rounds",
        "1",
        "--budget-s",
        "0",
        "--build-repeat",
        "1",
        "--quiet",
        "--validation",
        "--json",
        json.to_str().unwrap(),
        "--html",
        html.to_str().unwrap(),
    ]));
    let png = tmp("room.png");
    ok(&siroh(&[
        "render",
        "room",
        "--size",
        "48x32",
        "--png",
        png.to_str().unwrap(),
        "--validation",
    ]));
    let cost = tmp("room.cost.png");
    let page = tmp("report.html");
    let manifest = tmp("report.json");
    ok(&siroh(&[
        "report",
        page.to_str().unwrap(),
        "--bench",
        json.to_str().unwrap(),
        "--image",
        png.to_str().unwrap(),
        "--image",
        cost.to_str().unwrap(),
        "--json",
        manifest.to_str().unwrap(),
    ]));
    // --json: what the page holds, section by section.
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    assert_eq!(m["sections"][0][0], "Benchmark", "{m}");
    assert_eq!(m["sections"][0][1], json.to_str().unwrap());
    assert_eq!(m["sections"].as_array().unwrap().len(), 1);
    assert_eq!(m["images"].as_array().unwrap().len(), 2);
    assert_eq!(
        m["bytes"].as_u64().unwrap(),
        std::fs::metadata(&page).unwrap().len()
    );
    assert!(m["command"].as_str().unwrap().contains("report"), "{m}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let device = v["device"]["name"].as_str().unwrap();
    for (p, images) in [(&page, 2), (&html, 0)] {
        let dom = check_page(browser, p, images);
        assert!(dom.contains(device), "device {device} in {p:?}");
        assert!(
            dom.contains("id=\"bench-command\"")
                && dom.contains("bench room --rays primary,shadow"),
            "{dom}"
        );
        let rows: Vec<&str> = dom
            .lines()
            .filter(|l| l.starts_with("<tr><td>room</td>"))
            .collect();
        // The paper table's row, then per distribution (primary, shadow): sah, siroh, A/A copy.
        assert!(rows.len() >= 7, "{rows:#?}");
        for tree in ["<td>sah</td>", "<td>siroh</td>", "A/A"] {
            assert!(rows.iter().any(|r| r.contains(tree)), "{tree} in {rows:#?}");
        }
        for rays in ["primary", "shadow"] {
            assert!(
                rows.iter().any(|r| r.contains(&format!("<td>{rays}</td>"))),
                "{rays}"
            );
        }
    }
    // The checks catch what they are for: a script error and a network load in the same page.
    let broken = tmp("broken.html");
    let text = std::fs::read_to_string(&page).unwrap().replace(
        "</body>",
        "<script>no_such_function();</script><img src=\"http://example.invalid/x.png\"></body>",
    );
    std::fs::write(&broken, text).unwrap();
    let (dom, log) = load(browser, &broken);
    assert!(
        dom.contains("<p id=\"report-status\">report error: "),
        "{dom}"
    );
    assert!(
        log.contains("no_such_function") && log.contains("Content Security Policy"),
        "{log}"
    );
    // A bad input is one line naming the file.
    let out = siroh(&[
        "report",
        tmp("x.html").to_str().unwrap(),
        "--image",
        json.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bench.json: not a PNG file"));
    // A bench JSON where an accuracy or a compare JSON belongs (was accepted, exit 0).
    for (flag, by) in [
        ("--accuracy", "siroh accuracy"),
        ("--compare", "siroh compare --json"),
    ] {
        let out = siroh(&[
            "report",
            tmp("y.html").to_str().unwrap(),
            flag,
            json.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!(
                "bench.json: {flag} needs a JSON file written by {by}"
            )),
            "{err}"
        );
    }
}
