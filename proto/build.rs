//! Compiles `flatland.proto` with protox (pure Rust), so no system protoc is
//! needed, and generates the prost types. The compiled FileDescriptorSet is
//! kept too (`flatland.fds` in OUT_DIR): recordings carry it as their
//! channels' protobuf schema.

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=flatland.proto");
    let fds = protox::compile(["flatland.proto"], ["."])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("flatland.fds"), fds.encode_to_vec())?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
