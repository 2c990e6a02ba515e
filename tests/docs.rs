//! The commands of README.md and docs/ run as written in a clone. Each
//! ```sh block runs in bash in a copy of the clone (its files linked), with `caustic` on
//! the PATH as this build's binary: `caustic jobs` and `curl` talk to a live
//! server (the blocks' `localhost:8080` is this test's), the other
//! subcommands take `--dry-run` (they check their flags and files and, for
//! a render, load the scene, but render nothing). docs/benchmarks.md is a
//! record of measurements, each naming the assets it ran on, and is not run.

use caustic::server::{ServeConfig, Server};
use std::path::{Path, PathBuf};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Lines that are not run here, each with where it is run instead.
const RUN_ELSEWHERE: &[(&str, &str)] = &[
    ("./scripts/test.sh", "it is the command that runs this test"),
    (
        "docker ",
        "tests/container builds and runs the image as documented",
    ),
    ("scripts/fuzz.sh", "the test command runs it"),
];

/// The ```sh blocks of a Markdown file.
fn shell_blocks(markdown: &str) -> Vec<String> {
    let mut blocks = Vec::new();
    let mut current: Option<String> = None;
    for line in markdown.lines() {
        match (&mut current, line.trim_start()) {
            (None, l) if l == "```sh" || l == "```bash" => current = Some(String::new()),
            (Some(_), "```") => blocks.push(current.take().expect("open")),
            (Some(block), _) => {
                block.push_str(line);
                block.push('\n');
            }
            (None, _) => {}
        }
    }
    blocks
}

/// The block without the lines run elsewhere (a continued line goes with
/// its first).
fn runnable(block: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    for line in block.lines() {
        let starts_skipped = RUN_ELSEWHERE
            .iter()
            .any(|(prefix, _)| line.trim_start().starts_with(prefix));
        if starts_skipped || skipping {
            skipping = line.trim_end().ends_with('\\');
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// A folder of wrappers on the PATH: `caustic` (a dry run, but for `jobs`)
/// and `cargo run --release [-- ARGS]` as `caustic ARGS`.
fn wrappers(dir: &Path) {
    let binary = env!("CARGO_BIN_EXE_caustic");
    let caustic = format!(
        "#!/bin/sh\nfor a in \"$@\"; do case \"$a\" in --dry-run|jobs) exec {binary} \"$@\";; -*) ;; *) break;; esac; done\nexec {binary} --dry-run \"$@\"\n"
    );
    let cargo = "#!/bin/sh\nset -e\ncase \"$1 $2\" in\n\"run --release\") shift 2; [ \"$1\" = \"--\" ] && shift; exec caustic \"$@\";;\n\"install --locked\") [ \"$3 $4\" = \"--path .\" ] && [ -f Cargo.toml ] && exit 0;;\nesac\necho \"cargo $*: not a documented form\" >&2; exit 1\n";
    for (name, text) in [("caustic", caustic.as_str()), ("cargo", cargo)] {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_documented_command_runs_in_a_clone() {
    let data = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = Server::start(
        ServeConfig {
            data_dir: data.path().join("server"),
            oidn: false,
            ..Default::default()
        },
        listener,
    )
    .await
    .unwrap();
    let bin = data.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    // A clone's files, linked, so that what the commands write stays here.
    let clone = data.path().join("clone");
    std::fs::create_dir(&clone).unwrap();
    for entry in std::fs::read_dir(repo("")).unwrap() {
        let name = entry.unwrap().file_name();
        if name != "target" && name != ".git" {
            std::os::unix::fs::symlink(repo("").join(&name), clone.join(&name)).unwrap();
        }
    }
    wrappers(&bin);
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    let address = server.addr.to_string();

    let mut files: Vec<PathBuf> = vec![repo("README.md"), repo("clients/python/README.md")];
    for entry in std::fs::read_dir(repo("docs")).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "md") && !p.ends_with("benchmarks.md") {
            files.push(p);
        }
    }
    let mut ran = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        for (i, block) in shell_blocks(&text).iter().enumerate() {
            let script = runnable(block).replace("localhost:8080", &address);
            if script.trim().is_empty() {
                continue;
            }
            let (script, path, server_url) =
                (script.clone(), path.clone(), format!("http://{address}"));
            let clone = clone.clone();
            let out = tokio::task::spawn_blocking(move || {
                std::process::Command::new("bash")
                    .args(["-euo", "pipefail", "-c", &script])
                    .current_dir(&clone)
                    .env("PATH", path)
                    .env("CAUSTIC_SERVER", server_url)
                    .env("CAUSTIC_ADAPTER", "cpu")
                    .output()
                    .unwrap()
            })
            .await
            .unwrap();
            assert!(
                out.status.success(),
                "{} block {} failed:\n{block}\n{}{}",
                file.display(),
                i + 1,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            ran += 1;
        }
    }
    assert!(ran >= 4, "only {ran} blocks ran");
    server.stop().await.unwrap();
}

/// The scene format's example is scenes/example.json, and it loads.
#[test]
fn the_scene_format_example_is_a_scene() {
    let doc = std::fs::read_to_string(repo("docs/scene-format.md")).unwrap();
    let start = doc.find("```json\n").expect("the example") + "```json\n".len();
    let example = &doc[start..start + doc[start..].find("```").unwrap()];
    let file = std::fs::read_to_string(repo("scenes/example.json")).unwrap();
    assert_eq!(
        example, file,
        "docs/scene-format.md and scenes/example.json differ"
    );
    caustic::scene::load_scene(&repo("scenes/example.json")).unwrap();
}

#[test]
fn skipped_lines_are_only_those_run_elsewhere() {
    let block = "caustic render x.json \\\n  --spp 4\ndocker build -t caustic . \\\n  --pull\n./scripts/test.sh\ncurl localhost:8080\n";
    assert_eq!(
        runnable(block),
        "caustic render x.json \\\n  --spp 4\ncurl localhost:8080\n"
    );
}
