//! `dexrig export-mesh`: a built-in demo object written as OBJ (metres), e.g. for peer
//! benchmarks or a viewer.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use dexrig_fit::mesh::write_obj;

use crate::cmd::{load_any_mesh, output, remove_outputs_on_stop};

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct ExportMeshArgs {
    /// Built-in object: box (003_cracker_box size), cylinder (002_master_chef_can), sphere.
    #[arg(long, default_value = "box")]
    pub object: String,
    /// Output .obj path.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
}

/// Runs `dexrig export-mesh`.
///
/// # Errors
/// An unknown object, an output that may not be written there, or a write error.
pub fn command(a: ExportMeshArgs) -> anyhow::Result<ExitCode> {
    let ExportMeshArgs { object, out, force } = a;
    remove_outputs_on_stop("export-mesh")?;
    let (_, m) = load_any_mesh(&format!("builtin:{object}"))?;
    let mut file = output(&out, force, &[])?;
    write_obj(&m, file.file()).with_context(|| format!("{}: cannot write", out.display()))?;
    file.commit()?;
    println!(
        "wrote {} ({} vertices, {} triangles)",
        out.display(),
        m.vertices().len(),
        m.faces().len()
    );
    Ok(ExitCode::SUCCESS)
}
