//! Embeds libtorch's folder as an rpath in `dyad-node` and the tests, so they run without
//! LD_LIBRARY_PATH (torch-sys links libtorch dynamically but sets no rpath). On the robot PC the
//! launch script's DYAD_LIBTORCH covers a libtorch installed elsewhere.
fn main() {
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
