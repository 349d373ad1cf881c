//! The house's size rules, checked on every source file of the repository: no function longer
//! than [`MAX_FN_LINES`] lines and no file longer than [`MAX_FILE_LINES`] outside tests (a
//! file's `#[cfg(test)] mod tests { … }` block, `tests/`, `benches/` and `fuzz/` directories
//! are tests). A long function or file is split where it has seams; this test names the ones
//! that grew past the rule.
//!
//! The scan is lexical: a `fn` item's length runs from its `fn` line to the line of its closing
//! brace, counted with string and character literals and line comments blanked out.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};

const MAX_FN_LINES: usize = 80;
const MAX_FILE_LINES: usize = 600;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` file of the repository that is not a test, a bench, a fuzz target or built.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            let skipped = ["target", "tests", "benches", "fuzz", "node_modules"];
            if !name.starts_with('.') && !skipped.contains(&name.as_str()) {
                sources(&path, out);
            }
        } else if name.ends_with(".rs") && name != "tests.rs" && !name.ends_with("_tests.rs") {
            out.push(path);
        }
    }
}

/// The text before the file's test module, if it has one at its end.
fn without_tests(src: &str) -> &str {
    src.find("\n#[cfg(test)]\nmod tests {")
        .map_or(src, |i| &src[..i])
}

/// `line` with string and char literals and a trailing `//` comment blanked, so that only code
/// braces count. Crude (a raw string spanning lines is not followed), and enough for this code.
fn code_of(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' => {
                while let Some(d) = chars.next() {
                    match d {
                        '\\' => {
                            chars.next();
                        }
                        '"' => break,
                        _ => {}
                    }
                }
            }
            // A char literal ('{', '\n', '\''), not a lifetime ('a).
            '\'' => {
                let ahead: Vec<char> = chars.clone().take(2).collect();
                if ahead.first() == Some(&'\\') {
                    chars.next();
                    chars.next();
                    for d in chars.by_ref() {
                        if d == '\'' {
                            break;
                        }
                    }
                } else if ahead.get(1) == Some(&'\'') {
                    chars.next();
                    chars.next();
                }
            }
            '/' if chars.peek() == Some(&'/') => break,
            _ => out.push(c),
        }
    }
    out
}

/// Whether `line` starts a function item (`pub(crate) async unsafe extern "C" fn name`).
fn starts_fn(line: &str) -> bool {
    let mut words = line.split_whitespace().peekable();
    while let Some(w) = words.peek() {
        let w = *w;
        let qualifier = w == "pub"
            || w.starts_with("pub(")
            || ["const", "async", "unsafe", "extern", "\"C\""].contains(&w);
        if !qualifier {
            break;
        }
        words.next();
    }
    words.next() == Some("fn")
}

/// Each function of `src` longer than `max` lines: (name, first line, length).
fn long_functions(src: &str, max: usize) -> Vec<(String, usize, usize)> {
    let lines: Vec<String> = src.lines().map(code_of).collect();
    let mut long = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if !starts_fn(&lines[i]) {
            i += 1;
            continue;
        }
        let name: String = lines[i]
            .split("fn ")
            .nth(1)
            .unwrap_or("")
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let (mut depth, mut opened, mut j) = (0i32, false, i);
        while j < lines.len() {
            for c in lines[j].chars() {
                match c {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if (opened && depth <= 0) || (!opened && lines[j].trim_end().ends_with(';')) {
                break;
            }
            j += 1;
        }
        let len = j - i + 1;
        if opened && len > max {
            long.push((name, i + 1, len));
        }
        i = if opened { j + 1 } else { i + 1 };
    }
    long
}

#[test]
fn no_function_over_80_lines_and_no_file_over_600_outside_tests() {
    let root = root();
    let mut files = Vec::new();
    sources(&root, &mut files);
    assert!(files.len() > 100, "only {} sources found", files.len());
    let mut broken = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).unwrap();
        let code = without_tests(&src);
        let shown = f.strip_prefix(&root).unwrap_or(f).display().to_string();
        let lines = code.lines().count();
        if lines > MAX_FILE_LINES {
            broken.push(format!("{shown}: {lines} lines (at most {MAX_FILE_LINES})"));
        }
        for (name, at, len) in long_functions(code, MAX_FN_LINES) {
            broken.push(format!(
                "{shown}:{at}: fn {name} is {len} lines (at most {MAX_FN_LINES})"
            ));
        }
    }
    assert!(broken.is_empty(), "split these:\n{}", broken.join("\n"));
}

#[test]
fn the_scan_sees_what_it_is_meant_to_see() {
    let body = "    let x = 1;\n".repeat(MAX_FN_LINES);
    let long = format!("pub(crate) fn long() {{\n{body}}}\n");
    assert_eq!(
        long_functions(&long, MAX_FN_LINES),
        [("long".to_string(), 1, MAX_FN_LINES + 2)]
    );
    // Braces inside strings, chars and comments do not end a function early.
    let tricky = format!(
        "fn tricky() {{\n    let s = \"}}\"; let c = '}}'; // }}\n{body}}}\nfn next() {{}}\n"
    );
    let found = long_functions(&tricky, MAX_FN_LINES);
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].0, "tricky");
    // A declaration without a body, and lifetimes, are no functions to measure.
    let decl = format!("fn declared(x: &'a str);\n{body}");
    assert!(long_functions(&decl, MAX_FN_LINES).is_empty());
    // A file's trailing test module is not counted.
    let with_tests = "fn f() {}\n#[cfg(test)]\nmod tests {\n    fn t() {}\n}\n";
    assert_eq!(without_tests(with_tests), "fn f() {}");
}
