//! The documentation against the code (issue 31): every command's reference page names every
//! long option its `--help` prints, and the README stays a five-minute read that starts with
//! the two commands for a fresh machine.

use assert_cmd::Command;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    let p = root().join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `eeltrack ARGS --help`, which must succeed.
fn help(args: &[&str]) -> String {
    let out = Command::cargo_bin("eeltrack")
        .unwrap()
        .args(args)
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "eeltrack {args:?} --help failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The subcommands `eeltrack --help` lists under "Commands:" (clap's own `help`, which has no
/// options of its own, left out).
fn subcommands() -> Vec<String> {
    let text = help(&[]);
    let mut names = Vec::new();
    let mut listing = false;
    for line in text.lines() {
        if line.trim_end() == "Commands:" {
            listing = true;
            continue;
        }
        if !listing {
            continue;
        }
        if line.trim().is_empty() {
            break;
        }
        if let Some(name) = line.split_whitespace().next() {
            if name != "help" {
                names.push(name.to_string());
            }
        }
    }
    names
}

/// The long options of a `--help` text: the `--name` that starts an option's own line
/// (`      --calib <CALIB>` or `  -o, --output <OUTPUT>`), not those quoted in descriptions or
/// possible values (`- dopri5: … with --rtol/--atol`).
fn long_options(help: &str) -> Vec<String> {
    let mut flags = Vec::new();
    for line in help.lines() {
        let t = line.trim_start();
        let rest = if let Some(r) = t.strip_prefix("--") {
            r
        } else if let Some(r) = t.strip_prefix('-') {
            let mut chars = r.chars();
            let short = chars.next().is_some_and(|c| c.is_ascii_alphanumeric());
            match chars.as_str().strip_prefix(", --") {
                Some(r) if short => r,
                _ => continue,
            }
        } else {
            continue;
        };
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
            .collect();
        let flag = format!("--{name}");
        if !name.is_empty() && !flags.contains(&flag) {
            flags.push(flag);
        }
    }
    flags
}

/// Whether `page` mentions `flag` as a whole word (`--max-gap` does not count for `--max`).
fn mentions(page: &str, flag: &str) -> bool {
    let word = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    page.match_indices(flag)
        .any(|(i, _)| !page[i + flag.len()..].starts_with(word))
}

#[test]
fn reference_pages_match_help() {
    let commands = subcommands();
    for expected in [
        "process",
        "simulate",
        "compare",
        "fit",
        "diagnose",
        "batch",
        "render",
        "calibrate",
    ] {
        assert!(
            commands.iter().any(|c| c.as_str() == expected),
            "`eeltrack --help` does not list {expected}: {commands:?}"
        );
    }
    let mut missing = Vec::new();
    for c in &commands {
        let rel = format!("docs/reference/{c}.md");
        let Ok(page) = std::fs::read_to_string(root().join(&rel)) else {
            missing.push(format!(
                "{rel} does not exist (one page per command of `eeltrack --help`)"
            ));
            continue;
        };
        let flags = long_options(&help(&[c.as_str()]));
        assert!(
            flags.iter().any(|f| f.as_str() == "--help"),
            "no options read from `eeltrack {c} --help`: {flags:?}"
        );
        for flag in flags {
            if flag == "--help" || flag == "--version" {
                continue;
            }
            if !mentions(&page, &flag) {
                missing.push(format!(
                    "{rel} does not mention {flag} (`eeltrack {c} --help` lists it)"
                ));
            }
        }
    }
    assert!(missing.is_empty(), "{}", missing.join("\n"));
}

/// The fenced code blocks of a Markdown text, in order: (info string, body).
fn fenced_blocks(text: &str) -> Vec<(String, String)> {
    let mut blocks = Vec::new();
    let mut current: Option<(String, String)> = None;
    for line in text.lines() {
        let t = line.trim();
        if let Some((info, mut body)) = current.take() {
            if t == "```" {
                blocks.push((info, body));
            } else {
                body.push_str(line);
                body.push('\n');
                current = Some((info, body));
            }
        } else if let Some(info) = t.strip_prefix("```") {
            current = Some((info.trim().to_string(), String::new()));
        }
    }
    blocks
}

#[test]
fn readme_is_short_and_starts_with_the_two_commands() {
    let text = read("README.md");
    let lines = text.lines().count();
    assert!(
        lines <= 200,
        "README.md has {lines} lines: at most 200 (reference material goes to docs/)"
    );
    let blocks = fenced_blocks(&text);
    let want = ["bash scripts/sample.sh", "bash scripts/test.sh"];
    assert!(
        blocks.len() >= 2,
        "README.md has {} fenced blocks",
        blocks.len()
    );
    for (k, (info, body)) in blocks.iter().take(2).enumerate() {
        assert!(
            matches!(info.as_str(), "sh" | "bash" | "shell" | ""),
            "README.md's fenced block {} is `{info}`, not a shell command",
            k + 1
        );
        assert_eq!(
            body.trim(),
            want[k],
            "README.md's fenced block {} should be the command `{}`",
            k + 1,
            want[k]
        );
    }
    for script in ["scripts/sample.sh", "scripts/test.sh"] {
        assert!(root().join(script).is_file(), "{script} is missing");
    }
}

/// Every relative link of README.md and docs/**/*.md (outside code blocks) names a file that
/// exists.
#[test]
fn relative_links_point_to_files_that_exist() {
    let mut pages = vec![root().join("README.md")];
    let mut dirs = vec![root().join("docs")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                pages.push(p);
            }
        }
    }
    let mut broken = Vec::new();
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        let mut fenced = false;
        for line in text.lines() {
            if line.trim_start().starts_with("```") {
                fenced = !fenced;
                continue;
            }
            if fenced {
                continue;
            }
            for (i, _) in line.match_indices("](") {
                let rest = &line[i + 2..];
                let Some(end) = rest.find(')') else { continue };
                let target = rest[..end].split('#').next().unwrap_or("");
                if target.is_empty() || target.contains(':') {
                    continue;
                }
                if !page.parent().unwrap().join(target).exists() {
                    broken.push(format!("{}: {}", page.display(), &rest[..end]));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}
