//! Build script of caaps-envs. Only the `mujoco` feature needs it: it checks
//! that the MuJoCo shared library is where `MUJOCO_DYNAMIC_LINK_DIR` says
//! (failing with what to run otherwise) and puts that folder on the run path
//! of this package's tests, benches and examples.

use std::env;
use std::path::{Path, PathBuf};

const DYN_VAR: &str = "MUJOCO_DYNAMIC_LINK_DIR";
const STATIC_VAR: &str = "MUJOCO_STATIC_LINK_DIR";

fn fail(msg: &str) -> ! {
    for line in msg.lines() {
        println!("cargo::error={line}");
    }
    std::process::exit(1);
}

fn advice(workspace: &Path) -> String {
    let script = workspace.join("scripts/setup-mujoco.sh");
    let default_dir = workspace.join(".mujoco/lib");
    let mut s = format!(
        "the `mujoco` feature of caaps-envs needs the MuJoCo 3.17.0 shared library.\n\
         Run `{}` (it downloads the `mujoco==3.17.0` wheel from PyPI into\n\
         {}) and export the line it prints:\n    export {DYN_VAR}={}",
        script.display(),
        workspace.join(".mujoco").display(),
        default_dir.display(),
    );
    if default_dir.join("libmujoco.so").is_file() {
        s.push_str(&format!(
            "\n(the library is already in {}: only the export is missing)",
            default_dir.display()
        ));
    }
    s
}

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed={DYN_VAR}");
    println!("cargo::rerun-if-env-changed={STATIC_VAR}");
    if env::var_os("CARGO_FEATURE_MUJOCO").is_none() || env::var_os("DOCS_RS").is_some() {
        return;
    }
    let manifest = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let workspace = manifest.parent().unwrap_or(&manifest).to_path_buf();

    if env::var_os(STATIC_VAR).is_some() {
        // A static MuJoCo build: mujoco-rs checks it, nothing to find at run time.
        return;
    }
    let Some(dir) = env::var_os(DYN_VAR) else {
        fail(&format!("{DYN_VAR} is not set: {}", advice(&workspace)));
    };
    let dir = PathBuf::from(dir);
    if !dir.is_absolute() {
        fail(&format!(
            "{DYN_VAR}={} is not an absolute path: {}",
            dir.display(),
            advice(&workspace)
        ));
    }
    let lib = dir.join("libmujoco.so");
    if !lib.is_file() {
        fail(&format!(
            "{DYN_VAR}={} holds no libmujoco.so: {}",
            dir.display(),
            advice(&workspace)
        ));
    }
    println!("cargo::rerun-if-changed={}", lib.display());
    // The tests, benches and examples of this package find the library
    // through their run path; binaries of other packages need
    // LD_LIBRARY_PATH (or a run path of their own).
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
