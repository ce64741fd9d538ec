//! Every design-document citation in the code and every relative link in the README and
//! `docs/` resolves inside the repository: `docs/<file>.md §N` names a file that exists and has
//! a `## N.` heading, and `[text](path)` links to a file that exists.

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Files under `dir` whose names end with one of `exts`.
fn files(dir: &Path, exts: &[&str], out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if p.is_dir() {
            if !["target", ".git", "out", "node_modules"].contains(&name) {
                files(&p, exts, out);
            }
        } else if exts.iter().any(|x| name.ends_with(x)) {
            out.push(p);
        }
    }
}

/// `docs/<name>.md §N` citations in `text`.
fn citations(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("docs/") {
        rest = &rest[at + 5..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-' || *c == '.')
            .collect();
        let after = &rest[name.len()..];
        if let (true, Some(section)) = (name.ends_with(".md"), after.strip_prefix(" §")) {
            let n: String = section.chars().take_while(char::is_ascii_digit).collect();
            out.push((name, n));
        } else if name.ends_with(".md") {
            out.push((name, String::new()));
        }
    }
    out
}

#[test]
fn every_design_citation_in_the_code_resolves() {
    let root = repo();
    let mut sources = Vec::new();
    for d in ["crates", "python/src", "python/touchtrack", "bench", ".ci"] {
        files(
            &root.join(d),
            &[".rs", ".py", ".pyi", ".sh", ".md"],
            &mut sources,
        );
    }
    files(&root, &["README.md"], &mut sources);
    let mut checked = 0;
    for f in &sources {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        // Split so that this file does not cite them itself.
        let (spec, isam) = (concat!("SPEC", " §"), concat!("ISAM2", ".md"));
        assert!(
            !text.contains(spec) && !text.contains(isam),
            "{} cites a document outside the repository",
            f.display()
        );
        for (name, section) in citations(&text) {
            let doc = root.join("docs").join(&name);
            let body = std::fs::read_to_string(&doc)
                .unwrap_or_else(|_| panic!("{} cites docs/{name}, which is missing", f.display()));
            if !section.is_empty() {
                assert!(
                    body.lines()
                        .any(|l| l.starts_with(&format!("## {section}. "))),
                    "{} cites docs/{name} §{section}, which has no such section",
                    f.display()
                );
            }
            checked += 1;
        }
    }
    assert!(
        checked > 20,
        "only {checked} citations found: is the scan broken?"
    );
}

#[test]
fn every_relative_link_in_the_readme_and_docs_resolves() {
    let root = repo();
    let mut docs = vec![root.join("README.md")];
    files(&root.join("docs"), &[".md"], &mut docs);
    let mut checked = 0;
    for doc in &docs {
        let text = std::fs::read_to_string(doc).unwrap();
        let dir = doc.parent().unwrap();
        let mut rest = text.as_str();
        while let Some(at) = rest.find("](") {
            rest = &rest[at + 2..];
            let target: String = rest.chars().take_while(|c| *c != ')').collect();
            let path = target.split('#').next().unwrap_or("");
            if path.is_empty() || path.contains("://") || path.starts_with("mailto:") {
                continue;
            }
            assert!(
                dir.join(path).exists(),
                "{} links to {path}, which does not exist",
                doc.display()
            );
            checked += 1;
        }
    }
    assert!(checked >= 2, "only {checked} links found");
}
