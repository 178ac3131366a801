//! Embeds libtorch's folder as an rpath in the `dyad-sil` binary and its tests, so they run
//! without LD_LIBRARY_PATH (torch-sys links libtorch dynamically but sets no rpath).
fn main() {
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
