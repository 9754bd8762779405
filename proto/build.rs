//! Compiles `sitetrack/v1/*.proto` with protox (pure Rust: no protoc on the machine) and
//! generates the prost types.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = ["sitetrack/v1/tracks.proto", "sitetrack/v1/status.proto", "sitetrack/v1/safety.proto", "sitetrack/v1/panorama.proto"];
    for f in files {
        println!("cargo:rerun-if-changed={f}");
    }
    let descriptors = protox::compile(files, ["."])?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}
