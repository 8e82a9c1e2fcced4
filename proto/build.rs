//! Compiles `flatland.proto` with protox (pure Rust), so no system protoc is
//! needed, and generates the prost types.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=flatland.proto");
    let fds = protox::compile(["flatland.proto"], ["."])?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
