//! Embeds libtorch's folder as an rpath (torch-sys links it dynamically but sets no rpath), and
//! reads the version of that libtorch from its own header, for the bundle manifest's
//! `libtorch` field: the library the modules are traced with, not a version typed in.
use std::path::Path;

fn main() {
    let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        println!("cargo:rustc-env=DYAD_LIBTORCH_VERSION=unknown (torch-sys named no libtorch folder)");
        return;
    };
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    let include = Path::new(&lib).join("../include");
    // 2.8 and later define the numbers in headeronly/; earlier ones in the C++ API's header.
    let headers = [
        "torch/headeronly/version.h",
        "torch/csrc/api/include/torch/version.h",
    ];
    let version = headers.iter().find_map(|h| {
        let path = include.join(h);
        println!("cargo:rerun-if-changed={}", path.display());
        let text = std::fs::read_to_string(path).ok()?;
        let number = |name: &str| {
            text.lines()
                .find_map(|l| l.trim().strip_prefix(&format!("#define TORCH_VERSION_{name} ")))
                .map(|v| v.trim().to_string())
        };
        Some(format!(
            "{}.{}.{}",
            number("MAJOR")?,
            number("MINOR")?,
            number("PATCH")?
        ))
    });
    let version =
        version.unwrap_or_else(|| format!("unknown (no torch/version.h under {})", include.display()));
    println!("cargo:rustc-env=DYAD_LIBTORCH_VERSION={version}");
}
