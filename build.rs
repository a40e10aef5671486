//! Build script of the `caaps` facade. With the `mujoco` feature it puts the
//! folder named by `MUJOCO_DYNAMIC_LINK_DIR` on the run path of the `caaps`
//! binary, its examples and tests, so that they find `libmujoco.so` without
//! `LD_LIBRARY_PATH`. caaps-envs' own build script checks the folder and says
//! what to run when it is missing.

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        let dir = std::path::PathBuf::from(dir);
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
    }
}
