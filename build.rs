//! Builds the Arcade Learning Environment (C++, from the ale-py sdist unpacked by
//! `scripts/setup.sh`) and the crate's `extern "C"` shim, and sets the rpath to
//! libtorch so binaries and tests run with no environment variables.
use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=csrc/ale_shim.cpp");
    println!("cargo:rerun-if-env-changed=DEEPGA_ALE_SRC");

    let src = PathBuf::from(env::var("DEEPGA_ALE_SRC").unwrap_or_else(|_| ".deps/ale-src".into()));
    if !src.join("CMakeLists.txt").is_file() {
        panic!(
            "ALE sources not found at {}: run `bash scripts/setup.sh` first \
             (the README's commands run it for you)",
            src.display()
        );
    }
    if which("cmake").is_none() {
        panic!("cmake not found: run `bash scripts/setup.sh` (it installs Debian's cmake)");
    }

    // ALE's CMake forces LTO except for RelWithDebInfo; LTO objects do not link with
    // Rust's linker, so build RelWithDebInfo with release flags.
    let dst = cmake::Config::new(&src)
        .profile("RelWithDebInfo")
        .define("BUILD_CPP_LIB", "ON")
        .define("BUILD_PYTHON_LIB", "OFF")
        .define("BUILD_VECTOR_LIB", "OFF")
        .define("BUILD_VECTOR_XLA_LIB", "OFF")
        .define("BUILD_WASM_LIB", "OFF")
        .define("SDL_SUPPORT", "OFF")
        .define("CMAKE_INTERPROCEDURAL_OPTIMIZATION", "OFF")
        .define("CMAKE_CXX_FLAGS_RELWITHDEBINFO", "-O3 -DNDEBUG")
        .define("CMAKE_INSTALL_LIBDIR", "lib")
        .build();

    let include = dst.join("include");
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .opt_level(3)
        .define("NDEBUG", None)
        .warnings(false)
        .extra_warnings(false)
        .include(&include)
        .include(include.join("ale"))
        .file("csrc/ale_shim.cpp")
        .compile("ale_shim");

    println!(
        "cargo:rustc-link-search=native={}",
        dst.join("lib").display()
    );
    println!("cargo:rustc-link-lib=static=ale");
    println!("cargo:rustc-link-lib=dylib=z");
    println!("cargo:rustc-link-lib=dylib=stdc++");

    // torch-sys links libtorch dynamically but sets no rpath on final binaries.
    if let Ok(lib) = env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    } else {
        println!("cargo:warning=DEP_TCH_LIBTORCH_LIB not set: binaries need LD_LIBRARY_PATH to find libtorch");
    }
}

fn which(cmd: &str) -> Option<PathBuf> {
    env::var_os("PATH").and_then(|paths| {
        env::split_paths(&paths)
            .map(|p| p.join(cmd))
            .find(|p| p.is_file())
    })
}
