//! Two build steps:
//! - embeds libtorch's directory as an rpath so the binary and the tests find
//!   libtorch at run time without LD_LIBRARY_PATH;
//! - generates the gRPC messages, server and client from the one proto file,
//!   compiled by protox (pure Rust, no protoc), and keeps its encoded
//!   descriptors for server reflection and for turning the JSON the HTTP API
//!   sends into the same messages.
use std::path::PathBuf;

const PROTO: &str = "proto/himap/v1/api.proto";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }

    println!("cargo:rerun-if-changed={PROTO}");
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let mut compiler = protox::Compiler::new(["proto"])?;
    compiler.include_imports(true).include_source_info(true).open_file("himap/v1/api.proto")?;
    std::fs::write(out.join("himap_v1_descriptor.bin"), compiler.encode_file_descriptor_set())?;
    tonic_prost_build::configure().compile_fds(compiler.file_descriptor_set())?;
    Ok(())
}
