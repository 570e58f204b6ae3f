//! The documentation holds together: every relative link and image in the repository's Markdown
//! (the README, every page of `docs/`, and every other `README.md` outside `target/`) names a
//! file or folder that exists, `docs/README.md` links every page of `docs/` (no orphan page), and
//! the README stays a quick start of at most 200 lines. Links inside fenced code blocks and
//! inline code are not links; `http://`, `https://`, `mailto:` and `#anchor` targets are not
//! checked, and a `#anchor` suffix is dropped before the path is resolved.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test code: failing loudly is the point

use std::{
    fs,
    path::{Path, PathBuf},
};

/// Folders never searched for Markdown: build outputs, git's own, JavaScript packages.
const SKIPPED: &[&str] = &["target", ".git", "node_modules"];

/// Link targets that name no file of the repository.
const NOT_FILES: &[&str] = &["http://", "https://", "mailto:", "#"];

/// The README's longest allowed length, in lines.
const README_MAX_LINES: usize = 200;

/// The repository's root (this crate lives in `tests/`).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every Markdown file under `dir` (recursively, skipping [`SKIPPED`] folders), into `out`.
fn markdown_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap() {
        let entry = entry.unwrap();
        let (path, name) = (entry.path(), entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            if !SKIPPED.iter().any(|skipped| name == *skipped) {
                markdown_under(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "md") {
            out.push(path);
        }
    }
}

/// The Markdown whose links are checked: every `README.md` and every page of `docs/`.
fn checked_files() -> Vec<PathBuf> {
    let docs = root().join("docs");
    let mut all = Vec::new();
    markdown_under(&root(), &mut all);
    all.retain(|path| {
        path.starts_with(docs.as_path()) || path.file_name().is_some_and(|n| n == "README.md")
    });
    all.sort();
    all
}

/// `text` with the lines of fenced code blocks (```` ``` ```` or `~~~`) emptied; the line
/// count stays, so line numbers still point into the file.
fn without_fences(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut fence: Option<String> = None;
    for line in text.lines() {
        let trimmed = line.trim_start();
        if fence
            .as_deref()
            .is_some_and(|open| trimmed.starts_with(open))
        {
            fence = None;
        } else if fence.is_none() && (trimmed.starts_with("```") || trimmed.starts_with("~~~")) {
            let mark = trimmed.chars().next().unwrap();
            fence = Some(trimmed.chars().take_while(|&c| c == mark).collect());
        } else if fence.is_none() {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

/// How many backticks open `text`.
fn backtick_run(text: &str) -> usize {
    text.len() - text.trim_start_matches('`').len()
}

/// Where in `text` a run of exactly `run` backticks starts before the paragraph ends (a
/// blank line), if one does: the end of a code span opened by as many.
fn closing_run(text: &str, run: usize) -> Option<usize> {
    let paragraph = text.find("\n\n").unwrap_or(text.len());
    let mut at = 0;
    while let Some(i) = text[at..paragraph].find('`') {
        let start = at + i;
        let len = backtick_run(&text[start..]);
        if len == run {
            return Some(start);
        }
        at = start + len;
    }
    None
}

/// `text` with every inline code span (a run of backticks up to the next run of as many,
/// within one paragraph) removed but for its line breaks.
fn without_code_spans(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find('`') {
        out.push_str(&rest[..start]);
        let run = backtick_run(&rest[start..]);
        let inside = &rest[start + run..];
        match closing_run(inside, run) {
            Some(end) => {
                out.extend(inside[..end].chars().filter(|&c| c == '\n'));
                rest = &inside[end + run..];
            }
            None => {
                out.push_str(&rest[start..start + run]);
                rest = inside;
            }
        }
    }
    out.push_str(rest);
    out
}

/// A link target without the angle brackets that may enclose it (`<path>`).
fn bare(target: &str) -> &str {
    target.trim_start_matches('<').trim_end_matches('>')
}

/// The targets of the links and images of a Markdown text (`[text](target)`,
/// `![alt](target)`, `[label]: target`) outside code, each with its line number.
fn links(markdown: &str) -> Vec<(usize, String)> {
    let prose = without_code_spans(&without_fences(markdown));
    let mut found = Vec::new();
    for (index, line) in prose.lines().enumerate() {
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let end = after.find(')').unwrap_or(after.len());
            if let Some(target) = after[..end].split_whitespace().next() {
                found.push((index + 1, bare(target).to_owned()));
            }
            rest = &after[end..];
        }
        let definition = line
            .trim_start()
            .strip_prefix('[')
            .and_then(|l| l.split_once("]: "))
            .and_then(|(_, target)| target.split_whitespace().next());
        if let Some(target) = definition {
            found.push((index + 1, bare(target).to_owned()));
        }
    }
    found
}

/// The path a link in `file` names, or `None` for a target outside the repository's files (a
/// URL, an address, an anchor in the same page).
fn local_target(file: &Path, target: &str) -> Option<PathBuf> {
    if NOT_FILES.iter().any(|prefix| target.starts_with(prefix)) {
        return None;
    }
    let path = target.split_once('#').map_or(target, |(path, _)| path);
    Some(file.parent().unwrap().join(path))
}

/// `path` relative to the repository's root, for messages.
fn shown(path: impl AsRef<Path>) -> String {
    let path = path.as_ref();
    path.strip_prefix(root())
        .unwrap_or(path)
        .display()
        .to_string()
}

#[test]
fn every_relative_link_in_the_markdown_resolves() {
    let files = checked_files();
    for expected in [
        "README.md",
        "docs/README.md",
        "client/README.md",
        "deploy/README.md",
        "fuzz/README.md",
    ] {
        assert!(
            files.contains(&root().join(expected)),
            "{expected} is not among the checked files: {:?}",
            files.iter().map(shown).collect::<Vec<_>>()
        );
    }
    let mut checked = 0;
    let mut broken = Vec::new();
    for file in &files {
        let text = fs::read_to_string(file).unwrap();
        for (line, target) in links(&text) {
            let Some(path) = local_target(file, &target) else {
                continue;
            };
            checked += 1;
            if !path.exists() {
                broken.push(format!("{}:{line}: {target}", shown(file)));
            }
        }
    }
    assert!(
        checked >= 50,
        "only {checked} relative links found: is the link parser broken?"
    );
    assert!(
        broken.is_empty(),
        "{} broken links (file:line: target):\n{}",
        broken.len(),
        broken.join("\n")
    );
}

#[test]
fn the_contents_page_links_every_page_of_docs() {
    let docs = root().join("docs");
    let contents = docs.join("README.md");
    let linked: Vec<PathBuf> = links(&fs::read_to_string(&contents).unwrap())
        .iter()
        .filter_map(|(_, target)| local_target(&contents, target))
        .filter_map(|path| fs::canonicalize(path).ok())
        .collect();
    let mut orphans = Vec::new();
    for entry in fs::read_dir(docs).unwrap() {
        let page = entry.unwrap().path();
        if page == contents || page.extension().is_none_or(|e| e != "md") {
            continue;
        }
        if !linked.contains(&fs::canonicalize(&page).unwrap()) {
            orphans.push(shown(&page));
        }
    }
    orphans.sort();
    assert!(
        orphans.is_empty(),
        "docs/README.md does not link these pages: {orphans:?}"
    );
}

#[test]
fn the_readme_is_a_quick_start() {
    let readme = fs::read_to_string(root().join("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(
        lines <= README_MAX_LINES,
        "README.md has {lines} lines, more than {README_MAX_LINES}: move the detail into docs/"
    );
}

#[test]
fn links_are_found_outside_code_only() {
    let text = "See [a](a.md) and ![b](img/b.png \"title\").\n\
                `[not](code.md)` and ``[nor](this.md)``\n\
                ```sh\n[inside](fence.md)\n```\n\
                [c]: <c.md>\n\
                [d](https://example.com) [e](#anchor) [f](f.md#part)\n";
    let targets: Vec<String> = links(text).into_iter().map(|(_, t)| t).collect();
    assert_eq!(
        targets,
        [
            "a.md",
            "img/b.png",
            "c.md",
            "https://example.com",
            "#anchor",
            "f.md#part"
        ]
    );
    let file = Path::new("/repo/docs/page.md");
    assert_eq!(
        local_target(file, "f.md#part"),
        Some(PathBuf::from("/repo/docs/f.md"))
    );
    assert_eq!(local_target(file, "#anchor"), None);
    assert_eq!(local_target(file, "mailto:someone@example.com"), None);
}
