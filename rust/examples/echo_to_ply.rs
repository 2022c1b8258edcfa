//! Native use of the faceexpr crate, no Python involved: read a Cyberware Echo scan, mesh it
//! (voids skipped, seam stitched) and write a binary little-endian PLY with per-vertex normals.
//!
//! ```text
//! cargo run --release --example echo_to_ply -- ../shared/data/fran/fran_cut fran.ply
//! ```

use faceexpr::formats::echo::read_echo_scan;
use faceexpr::mesh::mesh_from_range;
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

fn run(input: &Path, output: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let (_header, scan) = read_echo_scan(input)?;
    let mesh = mesh_from_range(&scan.grid, &scan.range)?;
    let nv = mesh.vertices.len() / 3;
    let nt = mesh.triangles.len() / 3;
    let mut buf = Vec::with_capacity(64 + nv * 15 + nt * 13);
    write!(
        buf,
        "ply\nformat binary_little_endian 1.0\ncomment made by faceexpr echo_to_ply (mm, y up)\n"
    )?;
    write!(
        buf,
        "element vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
    )?;
    write!(buf, "property float nx\nproperty float ny\nproperty float nz\n")?;
    write!(
        buf,
        "element face {nt}\nproperty list uchar uint vertex_indices\nend_header\n"
    )?;
    for v in 0..nv {
        for k in 0..3 {
            buf.extend_from_slice(&mesh.vertices[3 * v + k].to_le_bytes());
        }
        for k in 0..3 {
            buf.extend_from_slice(&mesh.normals[3 * v + k].to_le_bytes());
        }
    }
    for t in mesh.triangles.chunks_exact(3) {
        buf.push(3);
        for &i in t {
            buf.extend_from_slice(&i.to_le_bytes());
        }
    }
    faceexpr::formats::write_atomic(output, &buf)?;
    println!(
        "{}: {} x {} grid -> {nv} vertices, {nt} triangles -> {}",
        input.display(),
        scan.grid.n_height,
        scan.grid.n_theta,
        output.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: echo_to_ply INPUT_ECHO OUTPUT.ply");
        return ExitCode::from(2);
    }
    match run(Path::new(&args[1]), Path::new(&args[2])) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("echo_to_ply: {e}");
            ExitCode::FAILURE
        }
    }
}
