//! Records the git commit the crate is built from, for `provenance`.
//!
//! `VERGEN_GIT_SHA` and `VERGEN_GIT_DIRTY` (untracked files left out) come from the `git`
//! command line. Outside a checkout they hold vergen's placeholder, which `provenance` reads as
//! "no commit". The script reruns when the checkout's HEAD moves (vergen's rule) and when any
//! source of the workspace changes, so the dirty flag never outlives the edit that made it.

use vergen_gitcl::{Emitter, Gitcl};

/// Everything whose edit changes what the binaries are, relative to this crate.
const WORKSPACE_SOURCES: [&str; 9] = [
    "src",
    "Cargo.toml",
    "../Cargo.toml",
    "../Cargo.lock",
    "../rt-controller/src",
    "../rt-controller/Cargo.toml",
    "../learner/src",
    "../learner/Cargo.toml",
    "config",
];

fn main() -> anyhow::Result<()> {
    let git = Gitcl::builder().sha(false).dirty(false).build();
    Emitter::default().add_instructions(&git)?.emit()?;
    for path in WORKSPACE_SOURCES {
        println!("cargo:rerun-if-changed={path}");
    }
    Ok(())
}
