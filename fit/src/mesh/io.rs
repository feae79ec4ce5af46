//! Mesh files: loaders for Wavefront OBJ (through `tobj`) and Stanford PLY (through `ply-rs-bw`),
//! and an OBJ writer.
//!
//! Loaders return a validated [`Mesh`] whose vertices are in **metres**: the file's coordinates
//! are multiplied by [`MeshUnits::scale_to_metres`] before validation. Every failure is a
//! [`MeshError`] that names the file (or the caller's source label); nothing read from a file
//! can make these functions panic.
//!
//! Face numbers in errors: errors found while parsing ([`MeshError::BadPolygon`], and
//! [`MeshError::FaceIndexOutOfRange`] from a loader) count the faces (polygons) as written in the
//! file, zero-based; errors found by [`Mesh::new`] afterwards ([`MeshError::DegenerateFace`])
//! count triangles after fan triangulation. The two agree for triangle-only files.

use std::fmt;
use std::io::Write;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::str::FromStr;

use nalgebra::Vector3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Encoding, Header, Property, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType,
};

use super::{Mesh, MeshError};

/// Units the coordinates in a mesh file are in; loaders convert them to metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MeshUnits {
    /// Metres (scale 1), e.g. the YCB google_16k scans in `shared/data/ycb`.
    #[default]
    Metres,
    /// Millimetres (scale 1e-3), e.g. BOP model files.
    Millimetres,
}

impl MeshUnits {
    /// The factor that turns a coordinate in these units into metres: 1 for
    /// [`MeshUnits::Metres`], 1e-3 for [`MeshUnits::Millimetres`].
    pub fn scale_to_metres(self) -> f64 {
        match self {
            Self::Metres => 1.0,
            Self::Millimetres => 1e-3,
        }
    }

    /// The short name accepted by [`FromStr`]: `"m"` or `"mm"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Metres => "m",
            Self::Millimetres => "mm",
        }
    }
}

impl fmt::Display for MeshUnits {
    /// Writes the short name, `m` or `mm`, so the value parses back with [`FromStr`].
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for MeshUnits {
    type Err = String;

    /// Parses `"m"` (metres) or `"mm"` (millimetres); anything else is an error naming the
    /// accepted values.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "m" => Ok(Self::Metres),
            "mm" => Ok(Self::Millimetres),
            other => Err(format!(
                "unknown mesh units {other:?}: expected \"m\" (metres) or \"mm\" (millimetres)"
            )),
        }
    }
}

/// Mesh file formats the loaders understand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (`.obj`, text). Polygons are fan-triangulated; materials, normals and
    /// texture coordinates are ignored.
    Obj,
    /// Stanford PLY (`.ply`): `ascii`, `binary_little_endian` or `binary_big_endian`.
    Ply,
}

impl MeshFormat {
    /// The format named by `path`'s extension (`obj` or `ply`, in any case), or `None` for
    /// any other extension or none.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?;
        if ext.eq_ignore_ascii_case("obj") {
            Some(Self::Obj)
        } else if ext.eq_ignore_ascii_case("ply") {
            Some(Self::Ply)
        } else {
            None
        }
    }
}

/// Reads the mesh file at `path`, choosing the format by its extension (see
/// [`MeshFormat::from_path`]), and returns it with vertices in metres (coordinates multiplied by
/// `units.scale_to_metres()`). Errors name the file as `path.display()`.
///
/// # Errors
/// [`MeshError::UnsupportedFormat`] for an extension other than `.obj`/`.ply` (checked before
/// the file is opened), [`MeshError::Io`] if the file cannot be read, and everything
/// [`load_mesh_from_bytes`] returns.
pub fn load_mesh(path: &Path, units: MeshUnits) -> Result<Mesh, MeshError> {
    let (bytes, format, source_name) = read_mesh_file(path)?;
    load_mesh_from_bytes(&bytes, format, units, &source_name)
}

/// Largest mesh file the path loaders ([`load_mesh`], [`load_mesh_points`],
/// [`load_mesh_repaired`]) read: 256 MiB. The meshes dexrig uses are far smaller (a YCB
/// google_16k scan is about 1.5 MB, a BOP model a few MB); parsing takes a few times the
/// file's size in memory, so the cap also bounds what a file can make the loaders allocate.
/// A larger file is refused by its size before it is read.
pub const MAX_MESH_FILE_BYTES: u64 = 256 << 20;

/// Reads at most `cap` bytes of the regular file `path` through `dexrig_files` (the one
/// rule for the user's files): a FIFO, device or directory is refused at once without
/// blocking, and a file over `cap` (named `cap_name` in the message) by its size before it
/// is read, or while reading if it grows. The error carries no path (the caller's error
/// names the file once).
pub(crate) fn read_file_capped(
    path: &Path,
    cap: u64,
    cap_name: &str,
    what: &str,
) -> std::io::Result<Vec<u8>> {
    use dexrig_files::FileError;
    let as_io = |e: FileError| match e {
        FileError::NotRegular { kind, .. } => std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{what} must be a regular file, but this is {kind}"),
        ),
        FileError::TooLarge { cap, .. } => std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {cap}-byte cap ({cap_name}); refused"),
        ),
        FileError::Io { cause, .. } => cause,
        other => std::io::Error::other(other.to_string()),
    };
    let file = dexrig_files::open_regular(path, what).map_err(as_io)?;
    if file.metadata()?.len() > cap {
        return Err(as_io(FileError::TooLarge {
            path: path.to_path_buf(),
            what: what.to_owned(),
            cap,
        }));
    }
    dexrig_files::read::read_open_capped(file, path, cap, what).map_err(as_io)
}

/// A mesh file's bytes, its format (from the extension, checked before the file is opened)
/// and its name for errors.
fn read_mesh_file(path: &Path) -> Result<(Vec<u8>, MeshFormat, String), MeshError> {
    let source_name = path.display().to_string();
    let format = MeshFormat::from_path(path).ok_or_else(|| MeshError::UnsupportedFormat {
        source_name: source_name.clone(),
    })?;
    let bytes = read_file_capped(
        path,
        MAX_MESH_FILE_BYTES,
        "MAX_MESH_FILE_BYTES",
        "the mesh file",
    )
    .map_err(|error| MeshError::Io {
        source_name: source_name.clone(),
        error,
    })?;
    Ok((bytes, format, source_name))
}

/// A mesh file's vertices and triangles as written (scaled to metres), not validated or
/// repaired: the model points of an evaluation (BOP's and the YCB-Video toolbox's metrics
/// average over a model's vertices as its file lists them).
///
/// # Errors
/// An unreadable or unparsable file.
pub fn load_mesh_points(path: &Path, units: MeshUnits) -> Result<RawMesh, MeshError> {
    let (bytes, format, source_name) = read_mesh_file(path)?;
    parse_scaled(&bytes, format, units, &source_name)
}

/// Like [`load_mesh`], but repairs duplicated vertices and the zero-area faces between them
/// ([`Mesh::new_repaired`]) instead of rejecting them; the report says what changed.
///
/// # Errors
/// As [`load_mesh`], for anything the repair does not cover.
pub fn load_mesh_repaired(
    path: &Path,
    units: MeshUnits,
) -> Result<(Mesh, super::RepairReport), MeshError> {
    let (bytes, format, source_name) = read_mesh_file(path)?;
    let (vertices, faces) = parse_scaled(&bytes, format, units, &source_name)?;
    Mesh::new_repaired(vertices, faces, &source_name)
}

fn parse_scaled(
    bytes: &[u8],
    format: MeshFormat,
    units: MeshUnits,
    source_name: &str,
) -> Result<RawMesh, MeshError> {
    let (mut vertices, faces) = match format {
        MeshFormat::Obj => read_obj(bytes, source_name)?,
        MeshFormat::Ply => read_ply(bytes, source_name)?,
    };
    let scale = units.scale_to_metres();
    for v in &mut vertices {
        *v *= scale;
    }
    Ok((vertices, faces))
}

/// Parses a mesh held in memory and returns it with vertices in metres (coordinates multiplied
/// by `units.scale_to_metres()` before validation by [`Mesh::new`]). `source_name` (a path or a
/// label) is used in every error.
///
/// OBJ (through `tobj`): all objects and groups in the file are merged into one mesh; polygons
/// are fan-triangulated; point and line elements, normals, texture coordinates and materials are
/// ignored (a missing `.mtl` file is not an error). Vertices come in `tobj`'s order, the order in
/// which faces first use them, with vertices no face uses left out; for files whose faces use
/// vertices in order (as [`write_obj`] writes meshes built that way, and as the YCB scans are)
/// that is the file's order. `tobj` repeats a vertex used by two objects/groups/materials once
/// per object. Coordinates are parsed at `tobj`'s precision: `f32` unless its `use_f64` feature
/// is enabled.
///
/// PLY (through `ply-rs-bw`): ascii, binary little or big endian. The `vertex` element needs
/// scalar `x`, `y`, `z` properties (`float` or `double`; integer types are accepted too); other
/// vertex properties (normals, colours, ...) and other elements are ignored. Faces come from the
/// `face` element's `vertex_indices` (or `vertex_index`) list of integers of any width;
/// polygons are fan-triangulated. A file without a `face` element is [`MeshError::Empty`].
///
/// # Errors
/// [`MeshError::Parse`] for malformed or truncated files, [`MeshError::BadPolygon`] for a PLY
/// face with fewer than 3 vertices, [`MeshError::FaceIndexOutOfRange`] for a face index that is
/// negative or past the last vertex, and the validation errors of [`Mesh::new`] (empty mesh,
/// non-finite vertex, degenerate face).
pub fn load_mesh_from_bytes(
    bytes: &[u8],
    format: MeshFormat,
    units: MeshUnits,
    source_name: &str,
) -> Result<Mesh, MeshError> {
    let (vertices, faces) = parse_scaled(bytes, format, units, source_name)?;
    Mesh::new(vertices, faces, source_name)
}

/// Writes `mesh` as Wavefront OBJ: a comment line, one `v x y z` line per vertex (metres,
/// printed in Rust's shortest round-trip form, so an `f64` parser reads back exactly the same
/// values), then one `f a b c` line per triangle with 1-based indices. The output is buffered
/// internally and flushed before returning.
///
/// # Errors
/// Any error from writing to `out`.
pub fn write_obj<W: Write>(mesh: &Mesh, out: W) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(out);
    writeln!(
        w,
        "# dexrig mesh, metres: {} vertices, {} triangles",
        mesh.vertices().len(),
        mesh.faces().len()
    )?;
    for v in mesh.vertices() {
        writeln!(w, "v {:?} {:?} {:?}", v.x, v.y, v.z)?;
    }
    for f in mesh.faces() {
        writeln!(
            w,
            "f {} {} {}",
            u64::from(f[0]) + 1,
            u64::from(f[1]) + 1,
            u64::from(f[2]) + 1
        )?;
    }
    w.flush()
}

/// A mesh file's vertices and triangles as read (before validation; [`load_mesh_points`]
/// gives them scaled to metres).
pub type RawMesh = (Vec<Vector3<f64>>, Vec<[u32; 3]>);

fn parse_error(source_name: &str, message: impl Into<String>) -> MeshError {
    MeshError::Parse {
        source_name: source_name.to_owned(),
        message: message.into(),
    }
}

fn too_many_vertices(source_name: &str) -> MeshError {
    parse_error(
        source_name,
        format!("more than {} vertices; indices must fit in u32", u32::MAX),
    )
}

// ------------------------------------------------------------------------------------------
// OBJ
// ------------------------------------------------------------------------------------------

fn read_obj(bytes: &[u8], source_name: &str) -> Result<RawMesh, MeshError> {
    // The struct update covers fields that exist only with tobj's optional features.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        triangulate: true,
        // Multi-index mode: `indices` index `positions` directly (single-index mode would split
        // vertices whose normals or texture coordinates differ).
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let ignore_materials =
        |_: &Path| -> tobj::MTLLoadResult { Ok((Vec::new(), Default::default())) };
    check_obj_indices(bytes, source_name)?;
    let mut reader = bytes;
    // tobj 4.0.5 has unchecked arithmetic on resolved relative (negative) texture/normal indices,
    // which overflows (a panic when overflow checks are on) for absurd values; contain that so a
    // bad file is an error and never a panic.
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
        tobj::load_obj_buf(&mut reader, &options, ignore_materials)
    }));
    let models = match result {
        Ok(Ok((models, _materials))) => models,
        Ok(Err(tobj::LoadError::FaceVertexOutOfBounds)) => {
            return Err(obj_out_of_range_error(bytes, source_name))
        }
        Ok(Err(e)) => return Err(parse_error(source_name, format!("OBJ: {e}"))),
        Err(_) => {
            return Err(parse_error(
                source_name,
                "OBJ: the OBJ parser (tobj) failed on malformed input",
            ))
        }
    };

    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for model in &models {
        let m = &model.mesh;
        if m.positions.len() % 3 != 0 || m.indices.len() % 3 != 0 {
            return Err(parse_error(
                source_name,
                format!(
                    "OBJ: object {:?}: {} position values and {} indices are not whole triples",
                    model.name,
                    m.positions.len(),
                    m.indices.len()
                ),
            ));
        }
        let base = vertices.len();
        vertices.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Vector3::new(p[0], p[1], p[2])),
        );
        for tri in m.indices.chunks_exact(3) {
            let mut face = [0_u32; 3];
            for (dst, &local) in face.iter_mut().zip(tri) {
                let global = usize::try_from(local)
                    .ok()
                    .and_then(|local| base.checked_add(local))
                    .and_then(|global| u32::try_from(global).ok())
                    .ok_or_else(|| too_many_vertices(source_name))?;
                *dst = global;
            }
            faces.push(face);
        }
    }
    if u32::try_from(vertices.len()).is_err() {
        return Err(too_many_vertices(source_name));
    }
    Ok((vertices, faces))
}

/// Refuses, before `tobj` sees them, face, line and point indices `tobj` would compute with
/// out of range: 0 in any slot (OBJ indices start at 1), a positive index above the file's
/// line count, or a relative (negative) index reaching before the first position, texture
/// coordinate or normal defined so far. tobj 4.0.5 turns index 0 into `usize::MAX`, resolves
/// relative indices as `count + x` cast to usize unchecked, and then multiplies them
/// (`vt * 2 + 1`, lib.rs:1055: an overflow panic with overflow checks; found twice by
/// cargo-fuzz, index 0 and `-12` after 5 texture coordinates, both in a texture coordinate
/// slot). A bad vertex slot is reported as [`obj_out_of_range_error`] does; a texture or
/// normal slot names the line.
fn check_obj_indices(bytes: &[u8], source_name: &str) -> Result<(), MeshError> {
    let text = String::from_utf8_lossy(bytes);
    let max = text.lines().count() as u64;
    // Positions, texture coordinates and normals defined so far (tobj's relative base).
    let mut defined = [0_u64; 3];
    for (line_index, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => defined[0] += 1,
            Some("vt") => defined[1] += 1,
            Some("vn") => defined[2] += 1,
            Some("f" | "l" | "p") => {
                for word in words {
                    for (slot, part) in word.split('/').enumerate().take(3) {
                        let Ok(i) = part.parse::<i64>() else {
                            continue; // empty (`1//3`) or not a number: tobj's own error
                        };
                        let bound = if i < 0 { defined[slot] } else { max };
                        if i != 0 && i.unsigned_abs() <= bound {
                            continue;
                        }
                        if slot == 0 {
                            return Err(obj_out_of_range_error(bytes, source_name));
                        }
                        let what = if slot == 1 {
                            "texture coordinate"
                        } else {
                            "normal"
                        };
                        let why = if i == 0 {
                            "is invalid (OBJ indices start at 1)".to_owned()
                        } else if i < 0 {
                            format!(
                                "reaches before the first ({} defined so far)",
                                defined[slot]
                            )
                        } else {
                            format!("is out of range (the file has {max} lines)")
                        };
                        return Err(parse_error(
                            source_name,
                            format!("OBJ line {}: {what} index {i} {why}", line_index + 1),
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// `tobj` reports an out-of-range face index without saying which face; find the first `f`
/// statement with an index outside the file's vertices (resolving relative indices as `tobj`
/// does) to report it. An index past the last vertex is [`MeshError::FaceIndexOutOfRange`]
/// (zero-based, as everywhere); index 0 (OBJ indices start at 1) and a relative index before
/// the first vertex are [`MeshError::Parse`] errors that name the face, the line and the index
/// as written. Falls back to a [`MeshError::Parse`] if none is found.
fn obj_out_of_range_error(bytes: &[u8], source_name: &str) -> MeshError {
    let text = String::from_utf8_lossy(bytes);
    let is_statement = |line: &str, keyword: &str| line.split_whitespace().next() == Some(keyword);
    let vertex_count = text.lines().filter(|l| is_statement(l, "v")).count();
    let count_i64 = i64::try_from(vertex_count).unwrap_or(i64::MAX);
    let mut vertices_so_far: i64 = 0;
    let mut face = 0_usize;
    for (line_index, line) in text.lines().enumerate() {
        let line_no = line_index + 1;
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => vertices_so_far = vertices_so_far.saturating_add(1),
            Some("f") => {
                for word in words {
                    let Some(Ok(written)) = word.split('/').next().map(str::parse::<i64>) else {
                        continue;
                    };
                    if written == 0 {
                        return parse_error(
                            source_name,
                            format!(
                                "OBJ line {line_no}: face {face}: vertex index 0 is invalid \
                                 (OBJ indices start at 1)"
                            ),
                        );
                    }
                    // OBJ indices are 1-based; negative ones count back from the last vertex
                    // defined so far.
                    let index = if written < 0 {
                        vertices_so_far.saturating_add(written)
                    } else {
                        written.saturating_sub(1)
                    };
                    if index < 0 {
                        return parse_error(
                            source_name,
                            format!(
                                "OBJ line {line_no}: face {face}: relative vertex index \
                                 {written} is before the first vertex ({vertices_so_far} \
                                 defined so far)"
                            ),
                        );
                    }
                    if index >= count_i64 {
                        return MeshError::FaceIndexOutOfRange {
                            source_name: source_name.to_owned(),
                            face,
                            vertex: u64::try_from(index).unwrap_or(u64::MAX),
                            vertex_count,
                        };
                    }
                }
                face += 1;
            }
            _ => {}
        }
    }
    parse_error(
        source_name,
        "OBJ: a face refers to a vertex that does not exist",
    )
}

// ------------------------------------------------------------------------------------------
// PLY
// ------------------------------------------------------------------------------------------

/// The face element's list property that holds vertex indices.
const PLY_INDEX_NAMES: [&str; 2] = ["vertex_indices", "vertex_index"];

/// One PLY `vertex` element: only x, y, z are kept.
#[derive(Debug, Default)]
struct PlyVertex {
    xyz: [Option<f64>; 3],
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let slot = match name {
            "x" => &mut self.xyz[0],
            "y" => &mut self.xyz[1],
            "z" => &mut self.xyz[2],
            _ => return PropertyAccessResult::Ignored,
        };
        match scalar_to_f64(&property) {
            Some(value) => {
                *slot = Some(value);
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// One PLY `face` element: only the vertex index list is kept (under either name).
#[derive(Debug, Default)]
struct PlyFace {
    vertex_indices: Option<Vec<i64>>,
    vertex_index: Option<Vec<i64>>,
}

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let slot = match name {
            "vertex_indices" => &mut self.vertex_indices,
            "vertex_index" => &mut self.vertex_index,
            _ => return PropertyAccessResult::Ignored,
        };
        match int_list_to_i64(property) {
            Some(list) => {
                *slot = Some(list);
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// Any other element: parsed (to get past it) and dropped.
#[derive(Debug)]
struct IgnoredElement;

impl PropertyAccess for IgnoredElement {
    fn new() -> Self {
        Self
    }
}

fn scalar_to_f64(property: &Property) -> Option<f64> {
    match *property {
        Property::Char(v) => Some(f64::from(v)),
        Property::UChar(v) => Some(f64::from(v)),
        Property::Short(v) => Some(f64::from(v)),
        Property::UShort(v) => Some(f64::from(v)),
        Property::Int(v) => Some(f64::from(v)),
        Property::UInt(v) => Some(f64::from(v)),
        Property::Float(v) => Some(f64::from(v)),
        Property::Double(v) => Some(v),
        _ => None,
    }
}

fn int_list_to_i64(property: Property) -> Option<Vec<i64>> {
    Some(match property {
        Property::ListChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUChar(v) => v.into_iter().map(i64::from).collect(),
        Property::ListShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUShort(v) => v.into_iter().map(i64::from).collect(),
        Property::ListInt(v) => v.into_iter().map(i64::from).collect(),
        Property::ListUInt(v) => v.into_iter().map(i64::from).collect(),
        _ => return None,
    })
}

fn is_integer(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Checks the header describes a mesh we can read; returns the name of the face index list
/// property if there is a `face` element.
fn check_ply_header(header: &Header) -> Result<Option<&'static str>, String> {
    let vertex = header
        .elements
        .get("vertex")
        .ok_or("no 'vertex' element in the header")?;
    for axis in ["x", "y", "z"] {
        match vertex.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(format!("vertex property '{axis}' is a list, not a number"))
            }
            None => return Err(format!("the 'vertex' element has no '{axis}' property")),
        }
    }
    let Some(face) = header.elements.get("face") else {
        return Ok(None);
    };
    let present: Vec<&'static str> = PLY_INDEX_NAMES
        .into_iter()
        .filter(|name| face.properties.contains_key(*name))
        .collect();
    let name = match present.as_slice() {
        [name] => *name,
        [] => {
            return Err(
                "the 'face' element has no 'vertex_indices' or 'vertex_index' list".to_owned(),
            )
        }
        _ => {
            return Err(
                "the 'face' element has both 'vertex_indices' and 'vertex_index'".to_owned(),
            )
        }
    };
    match face.properties.get(name).map(|p| &p.data_type) {
        Some(PropertyType::List(_, item)) if is_integer(item) => Ok(Some(name)),
        _ => Err(format!("face property '{name}' is not a list of integers")),
    }
}

/// Refuses, before reading, a payload the header says is larger than the bytes that follow it:
/// a truncated file, or a header whose counts would make the reader loop or allocate without
/// bound. Binary elements need at least their fixed-size fields; ascii ones at least two
/// bytes per property (a digit and a space or newline), less the last newline; no element is
/// allowed less than one byte. So the records a header can make the reader allocate are
/// bounded by the file's size.
fn check_ply_payload_size(header: &Header, available: usize) -> Result<(), String> {
    let mut needed: u64 = 0;
    for element in header.elements.values() {
        let properties = u64::try_from(element.properties.len()).unwrap_or(u64::MAX);
        let per_element = match header.encoding {
            Encoding::Ascii => properties.saturating_mul(2).max(1),
            Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => element
                .properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(t) => scalar_size(t),
                    PropertyType::List(count, _) => scalar_size(count),
                })
                .sum::<u64>()
                .max(1),
        };
        let count = u64::try_from(element.count).unwrap_or(u64::MAX);
        needed = needed.saturating_add(count.saturating_mul(per_element));
    }
    if header.encoding == Encoding::Ascii {
        needed = needed.saturating_sub(1); // the last line may lack its newline
    }
    let available = u64::try_from(available).unwrap_or(u64::MAX);
    if needed > available {
        return Err(format!(
            "the header declares at least {needed} bytes of element data but only {available} \
             follow it (truncated file?)"
        ));
    }
    Ok(())
}

fn read_ply(bytes: &[u8], source_name: &str) -> Result<RawMesh, MeshError> {
    let ply_error = |message: String| parse_error(source_name, format!("PLY: {message}"));
    let mut reader = Reader::new(bytes);
    let header = Parser::<IgnoredElement>::new()
        .read_header(&mut reader)
        .map_err(|e| ply_error(e.to_string()))?;
    let index_name = check_ply_header(&header).map_err(ply_error)?;
    check_ply_payload_size(&header, reader.get_ref().len()).map_err(ply_error)?;

    let mut vertex_records = Vec::new();
    let mut face_records = Vec::new();
    for (name, element) in &header.elements {
        let result = match name.as_str() {
            "vertex" => Parser::<PlyVertex>::new()
                .read_payload_for_element(&mut reader, element, &header)
                .map(|records| vertex_records = records),
            "face" => Parser::<PlyFace>::new()
                .read_payload_for_element(&mut reader, element, &header)
                .map(|records| face_records = records),
            _ => Parser::<IgnoredElement>::new()
                .read_payload_for_element(&mut reader, element, &header)
                .map(drop),
        };
        result.map_err(|e| ply_error(format!("element '{name}': {e}")))?;
    }

    let mut vertices = Vec::with_capacity(vertex_records.len());
    for (index, record) in vertex_records.iter().enumerate() {
        let [Some(x), Some(y), Some(z)] = record.xyz else {
            return Err(ply_error(format!("vertex {index} lacks x, y or z")));
        };
        vertices.push(Vector3::new(x, y, z));
    }
    let vertex_count = vertices.len();
    if u32::try_from(vertex_count).is_err() {
        return Err(too_many_vertices(source_name));
    }
    let count_i64 = i64::try_from(vertex_count).map_err(|_| too_many_vertices(source_name))?;

    let mut faces = Vec::with_capacity(face_records.len());
    for (face, record) in face_records.iter().enumerate() {
        let list = match index_name {
            Some("vertex_index") => record.vertex_index.as_deref(),
            _ => record.vertex_indices.as_deref(),
        }
        .unwrap_or(&[]);
        if list.len() < 3 {
            return Err(MeshError::BadPolygon {
                source_name: source_name.to_owned(),
                face,
                count: list.len(),
            });
        }
        let mut polygon = Vec::with_capacity(list.len());
        for &index in list {
            let checked = if (0..count_i64).contains(&index) {
                u32::try_from(index).ok()
            } else {
                None
            };
            let Some(index32) = checked else {
                return Err(match u64::try_from(index) {
                    Ok(vertex) => MeshError::FaceIndexOutOfRange {
                        source_name: source_name.to_owned(),
                        face,
                        vertex,
                        vertex_count,
                    },
                    Err(_) => ply_error(format!(
                        "face {face}: vertex index {index} is negative (PLY indices start at 0)"
                    )),
                });
            };
            polygon.push(index32);
        }
        // Fan triangulation keeps the polygon's winding: (0, k, k + 1).
        if let Some((&first, rest)) = polygon.split_first() {
            for pair in rest.windows(2) {
                if let [b, c] = *pair {
                    faces.push([first, b, c]);
                }
            }
        }
    }
    Ok((vertices, faces))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A tetrahedron whose faces use the vertices in order (so tobj keeps the file's order),
    /// counter-clockwise seen from outside.
    const TETRA: [[f64; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.0, 0.1],
    ];
    const TETRA_FACES: [[u32; 3]; 4] = [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]];

    fn obj(text: &str) -> Result<Mesh, MeshError> {
        load_mesh_from_bytes(
            text.as_bytes(),
            MeshFormat::Obj,
            MeshUnits::Metres,
            "test.obj",
        )
    }

    fn ply(bytes: &[u8]) -> Result<Mesh, MeshError> {
        load_mesh_from_bytes(bytes, MeshFormat::Ply, MeshUnits::Metres, "test.ply")
    }

    /// Checks the error's message names its source, and returns it for matching.
    fn named(result: Result<Mesh, MeshError>, source: &str) -> MeshError {
        let err = result.expect_err("expected an error");
        let text = err.to_string();
        assert!(text.contains(source), "{text:?} does not name {source:?}");
        err
    }

    fn tetra_obj() -> String {
        let mut s = String::from("# tetrahedron\n");
        for v in TETRA {
            s += &format!("v {} {} {}\n", v[0], v[1], v[2]);
        }
        for f in TETRA_FACES {
            s += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        s
    }

    fn tetra_f32() -> Vec<Vector3<f64>> {
        TETRA
            .iter()
            .map(|v| v.map(|c| f64::from(c as f32)))
            .map(Vector3::from)
            .collect()
    }

    fn tetra_f64() -> Vec<Vector3<f64>> {
        TETRA.iter().copied().map(Vector3::from).collect()
    }

    /// `tobj` parses in f32 unless its `use_f64` feature is on.
    fn tobj_parses_f64() -> bool {
        fn elem_size<T>(_: &[T]) -> usize {
            std::mem::size_of::<T>()
        }
        elem_size(&tobj::Mesh::default().positions) == 8
    }

    fn ascii_ply_header(face_list: &str, faces: usize) -> String {
        format!(
            "ply\nformat ascii 1.0\ncomment made by a test\nelement vertex 4\n\
             property float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\n\
             element face {faces}\nproperty {face_list}\nend_header\n"
        )
    }

    fn tetra_ascii_ply() -> String {
        let mut s = ascii_ply_header("list uchar int vertex_indices", 4);
        for v in TETRA {
            s += &format!("{} {} {} 0 0 1 255 128 0\n", v[0], v[1], v[2]);
        }
        for f in TETRA_FACES {
            s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
        }
        s
    }

    #[derive(Clone, Copy)]
    enum Order {
        Little,
        Big,
    }

    struct Bin {
        out: Vec<u8>,
        order: Order,
    }

    impl Bin {
        fn new(header: &str, order: Order) -> Self {
            Self {
                out: header.as_bytes().to_vec(),
                order,
            }
        }
        fn put<const N: usize>(&mut self, le: [u8; N], be: [u8; N]) {
            self.out.extend(match self.order {
                Order::Little => le,
                Order::Big => be,
            });
        }
        fn f32(&mut self, v: f32) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn f64(&mut self, v: f64) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn i32(&mut self, v: i32) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn u32(&mut self, v: u32) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn i16(&mut self, v: i16) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn u16(&mut self, v: u16) {
            self.put(v.to_le_bytes(), v.to_be_bytes());
        }
        fn u8(&mut self, v: u8) {
            self.out.push(v);
        }
    }

    /// Binary little-endian tetrahedron, float coordinates, `list uchar int`, plus an `edge`
    /// element after the faces that the loader must skip.
    fn tetra_ply_le_float() -> Vec<u8> {
        let header = "ply\nformat binary_little_endian 1.0\nelement vertex 4\n\
                      property float x\nproperty float y\nproperty float z\nproperty uchar red\n\
                      element face 4\nproperty list uchar int vertex_indices\n\
                      element edge 2\nproperty int vertex1\nproperty int vertex2\nend_header\n";
        let mut b = Bin::new(header, Order::Little);
        for v in TETRA {
            for c in v {
                b.f32(c as f32);
            }
            b.u8(7);
        }
        for f in TETRA_FACES {
            b.u8(3);
            for i in f {
                b.i32(i as i32);
            }
        }
        for (p, q) in [(0, 1), (1, 2)] {
            b.i32(p);
            b.i32(q);
        }
        b.out
    }

    #[test]
    fn units_parse_display_and_scale() {
        assert_eq!("m".parse::<MeshUnits>(), Ok(MeshUnits::Metres));
        assert_eq!("mm".parse::<MeshUnits>(), Ok(MeshUnits::Millimetres));
        let err = "cm".parse::<MeshUnits>().unwrap_err();
        assert!(
            err.contains("\"m\"") && err.contains("\"mm\"") && err.contains("cm"),
            "{err}"
        );
        assert!("".parse::<MeshUnits>().is_err());
        assert_eq!(MeshUnits::default(), MeshUnits::Metres);
        assert_eq!(MeshUnits::Metres.scale_to_metres(), 1.0);
        assert_eq!(MeshUnits::Millimetres.scale_to_metres(), 1e-3);
        for u in [MeshUnits::Metres, MeshUnits::Millimetres] {
            assert_eq!(u.to_string().parse::<MeshUnits>(), Ok(u));
        }
    }

    #[test]
    fn format_from_extension_ignores_case() {
        let f = |p: &str| MeshFormat::from_path(Path::new(p));
        assert_eq!(f("a/b/model.obj"), Some(MeshFormat::Obj));
        assert_eq!(f("MODEL.OBJ"), Some(MeshFormat::Obj));
        assert_eq!(f("x.Ply"), Some(MeshFormat::Ply));
        assert_eq!(f("x.stl"), None);
        assert_eq!(f("obj"), None);
        assert_eq!(f("x.obj.gz"), None);
        assert_eq!(f(""), None);
    }

    #[test]
    fn obj_tetrahedron_loads() {
        let mesh = obj(&tetra_obj()).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        let expected = if tobj_parses_f64() {
            tetra_f64()
        } else {
            tetra_f32()
        };
        assert_eq!(mesh.vertices(), &expected[..]);
    }

    #[test]
    fn obj_relative_indices_and_ignored_attributes() {
        let text = "mtllib does_not_exist.mtl\n\
                    v 0 0 0\nv 0 0.1 0\nv 0.1 0 0\nv 0 0 0.1\n\
                    vt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\n\
                    usemtl missing_material\n\
                    f 1/1/1 2/2/1 3/3/1\nf -4//1 -1//1 -3//1\nf 1/1 3/3 4/1\nf 2 4 3\n\
                    l 1 2\n";
        let mesh = obj(text).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        assert_eq!(mesh.vertices().len(), 4);
    }

    #[test]
    fn obj_objects_are_merged_with_offset_indices() {
        let text = format!(
            "o first\n{}o second\nv 2 0 0\nv 3 0 0\nv 2 1 0\nf 5 6 7\n",
            tetra_obj()
        );
        let mesh = obj(&text).unwrap();
        assert_eq!(mesh.vertices().len(), 7);
        assert_eq!(mesh.faces().len(), 5);
        assert_eq!(mesh.faces()[4], [4, 5, 6]);
        assert_eq!(mesh.vertices()[4], Vector3::new(2.0, 0.0, 0.0));
    }

    #[test]
    fn obj_quads_are_fan_triangulated_and_mm_scaled() {
        // A 10 mm cube written with quads.
        let text = "v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\n\
                    v 0 0 10\nv 10 0 10\nv 10 10 10\nv 0 10 10\n\
                    f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 4 8 7 3\nf 1 5 8 4\nf 2 3 7 6\n";
        let mesh = load_mesh_from_bytes(
            text.as_bytes(),
            MeshFormat::Obj,
            MeshUnits::Millimetres,
            "cube.obj",
        )
        .unwrap();
        assert_eq!(mesh.vertices().len(), 8);
        assert_eq!(mesh.faces().len(), 12);
        let (lo, hi) = mesh.bounds();
        assert_eq!(lo, Vector3::zeros());
        assert!((hi - Vector3::repeat(0.01)).norm() < 1e-15, "{hi}");
        assert!((mesh.area() - 6e-4).abs() < 1e-15, "{}", mesh.area());
        // The first quad (1 4 3 2) becomes the fan (1 4 3), (1 3 2).
        let tri = |i| mesh.triangle(i).unwrap();
        assert_eq!(tri(0)[0], tri(1)[0]);
        assert_eq!(tri(0)[2], tri(1)[1]);
    }

    #[test]
    fn ply_ascii_tetrahedron_loads() {
        let mesh = ply(tetra_ascii_ply().as_bytes()).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        assert_eq!(mesh.vertices(), &tetra_f32()[..]);
    }

    #[test]
    fn ply_ascii_quad_with_vertex_index_name() {
        // Square pyramid: quad base and four triangles, faces as `vertex_index`, uint items.
        let mut s = String::from(
            "ply\r\nformat ascii 1.0\r\nelement vertex 5\r\nproperty double x\r\n\
             property double y\r\nproperty double z\r\nelement face 5\r\n\
             property list uchar uint vertex_index\r\nend_header\r\n",
        );
        s += "0 0 0\r\n1 0 0\r\n1 1 0\r\n0 1 0\r\n0.5 0.5 1\r\n";
        s += "4 0 3 2 1\r\n3 0 1 4\r\n3 1 2 4\r\n3 2 3 4\r\n3 3 0 4\r\n";
        let mesh = ply(s.as_bytes()).unwrap();
        assert_eq!(mesh.vertices().len(), 5);
        assert_eq!(&mesh.faces()[..2], &[[0, 3, 2], [0, 2, 1]]);
        assert_eq!(mesh.faces().len(), 6);
        let expected = 1.0 + 2.0 * 1.25_f64.sqrt();
        assert!((mesh.area() - expected).abs() < 1e-12);
    }

    #[test]
    fn ply_binary_little_endian_float() {
        let mesh = ply(&tetra_ply_le_float()).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        assert_eq!(mesh.vertices(), &tetra_f32()[..]);
    }

    #[test]
    fn ply_binary_little_endian_double_is_exact() {
        let header = "ply\nformat binary_little_endian 1.0\nelement vertex 4\n\
                      property double x\nproperty double y\nproperty double z\n\
                      property float nx\nelement face 4\n\
                      property list int uint vertex_indices\nproperty uchar flags\nend_header\n";
        let mut b = Bin::new(header, Order::Little);
        for v in TETRA {
            for c in v {
                b.f64(c);
            }
            b.f32(1.0);
        }
        for f in TETRA_FACES {
            b.i32(3);
            for i in f {
                b.u32(i);
            }
            b.u8(0);
        }
        let mesh = ply(&b.out).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        assert_eq!(mesh.vertices(), &tetra_f64()[..]);
    }

    #[test]
    fn ply_binary_big_endian() {
        // A leading element with a list property that must be skipped; `list ushort short`.
        let header = "ply\nformat binary_big_endian 1.0\nelement camera 1\n\
                      property list uchar float params\nelement vertex 4\n\
                      property float x\nproperty float y\nproperty float z\nelement face 4\n\
                      property list ushort short vertex_indices\nend_header\n";
        let mut b = Bin::new(header, Order::Big);
        b.u8(2);
        b.f32(1.5);
        b.f32(-2.5);
        for v in TETRA {
            for c in v {
                b.f32(c as f32);
            }
        }
        for f in TETRA_FACES {
            b.u16(3);
            for i in f {
                b.i16(i as i16);
            }
        }
        let mesh = ply(&b.out).unwrap();
        assert_eq!(mesh.faces(), &TETRA_FACES[..]);
        assert_eq!(mesh.vertices(), &tetra_f32()[..]);
    }

    #[test]
    fn millimetres_scale_by_1e_minus_3() {
        let text = "v 0 0 0\nv 25 0 0\nv 0 40 0\nf 1 2 3\n";
        let m = load_mesh_from_bytes(
            text.as_bytes(),
            MeshFormat::Obj,
            MeshUnits::Millimetres,
            "a",
        )
        .unwrap();
        assert_eq!(m.vertices()[1], Vector3::new(25.0 * 1e-3, 0.0, 0.0));
        assert_eq!(m.vertices()[2], Vector3::new(0.0, 40.0 * 1e-3, 0.0));
        let p = load_mesh_from_bytes(
            tetra_ascii_ply().as_bytes(),
            MeshFormat::Ply,
            MeshUnits::Millimetres,
            "b",
        )
        .unwrap();
        for (got, want) in p.vertices().iter().zip(tetra_f32()) {
            assert_eq!(*got, want * 1e-3);
        }
    }

    #[test]
    fn scaling_happens_before_validation() {
        // A triangle 1e-4 units on a side: fine in metres (area ~4e-9 m²), degenerate in
        // millimetres (~4e-15 m² < MIN_TRIANGLE_AREA_M2).
        let text = "v 0 0 0\nv 0.0001 0 0\nv 0 0.0001 0\nf 1 2 3\n";
        let load = |units| load_mesh_from_bytes(text.as_bytes(), MeshFormat::Obj, units, "tiny");
        assert!(load(MeshUnits::Metres).is_ok());
        let err = named(load(MeshUnits::Millimetres), "tiny");
        assert!(
            matches!(err, MeshError::DegenerateFace { face: 0, .. }),
            "{err}"
        );
    }

    #[test]
    fn nan_vertex_is_reported_with_its_index() {
        let text = tetra_obj().replace("v 0.1 0 0", "v nan 0 0");
        let err = named(obj(&text), "test.obj");
        assert!(
            matches!(err, MeshError::NonFiniteVertex { index: 2, .. }),
            "{err}"
        );

        let text = tetra_obj().replace("v 0 0 0.1", "v 0 0 1e40");
        if !tobj_parses_f64() {
            // 1e40 overflows f32 to infinity.
            let err = named(obj(&text), "test.obj");
            assert!(
                matches!(err, MeshError::NonFiniteVertex { index: 3, .. }),
                "{err}"
            );
        }

        let mut bytes = tetra_ply_le_float();
        let header_len = bytes.len() - (4 * 13 + 4 * 13 + 2 * 8);
        // vertex 1, y coordinate
        bytes[header_len + 13 + 4..header_len + 13 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        let err = named(ply(&bytes), "test.ply");
        assert!(
            matches!(err, MeshError::NonFiniteVertex { index: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn out_of_range_face_is_reported_with_face_and_vertex() {
        let text = tetra_obj().replace("f 1 4 2", "f 1 4 9");
        let err = named(obj(&text), "test.obj");
        assert!(
            matches!(
                err,
                MeshError::FaceIndexOutOfRange {
                    face: 1,
                    vertex: 8,
                    vertex_count: 4,
                    ..
                }
            ),
            "{err}"
        );
        // Index 0 and a relative index before the first vertex are named as written, with
        // the face and the line (never as vertex 18446744073709551615).
        for (bad, want) in [
            (
                "f 1 -5 2",
                "line 8: face 2: relative vertex index -5 is before the first vertex",
            ),
            (
                "f 0 1 2",
                "line 8: face 2: vertex index 0 is invalid (OBJ indices start at 1)",
            ),
        ] {
            let text = tetra_obj().replace("f 1 3 4", bad);
            let err = named(obj(&text), "test.obj");
            assert!(
                matches!(err, MeshError::Parse { .. }) && err.to_string().contains(want),
                "{bad}: {err}"
            );
        }

        let text = tetra_ascii_ply().replace("3 0 2 3\n", "3 0 2 7\n");
        let err = named(ply(text.as_bytes()), "test.ply");
        assert!(
            matches!(
                err,
                MeshError::FaceIndexOutOfRange {
                    face: 2,
                    vertex: 7,
                    vertex_count: 4,
                    ..
                }
            ),
            "{err}"
        );
        let text = tetra_ascii_ply().replace("3 1 3 2\n", "3 1 -1 2\n");
        let err = named(ply(text.as_bytes()), "test.ply");
        assert!(
            matches!(err, MeshError::Parse { .. })
                && err
                    .to_string()
                    .contains("face 3: vertex index -1 is negative"),
            "{err}"
        );
    }

    #[test]
    fn degenerate_faces_are_rejected() {
        let text = tetra_obj().replace("f 1 3 4", "f 1 1 4");
        let err = named(obj(&text), "test.obj");
        assert!(
            matches!(
                err,
                MeshError::DegenerateFace {
                    face: 2,
                    a: 0,
                    b: 0,
                    c: 3,
                    ..
                }
            ),
            "{err}"
        );

        let s = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                 property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
                 end_header\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n";
        let err = named(ply(s.as_bytes()), "test.ply");
        assert!(
            matches!(err, MeshError::DegenerateFace { face: 0, .. }),
            "{err}"
        );
    }

    #[test]
    fn ply_face_with_fewer_than_three_vertices_is_a_bad_polygon() {
        for (line, count) in [("2 0 1\n", 2), ("0\n", 0)] {
            let text = tetra_ascii_ply().replace("3 0 3 1\n", line);
            let err = named(ply(text.as_bytes()), "test.ply");
            assert!(
                matches!(err, MeshError::BadPolygon { face: 1, count: c, .. } if c == count),
                "{err}"
            );
        }
    }

    #[test]
    fn empty_inputs() {
        for text in ["", "# only a comment\n", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"] {
            let err = named(obj(text), "test.obj");
            assert!(
                matches!(err, MeshError::Empty { faces: 0, .. }),
                "{text:?}: {err}"
            );
        }
        let err = named(ply(b""), "test.ply");
        assert!(matches!(err, MeshError::Parse { .. }), "{err}");

        // A point cloud: vertices but no face element.
        let cloud = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n\
                     property float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n";
        let err = named(ply(cloud.as_bytes()), "test.ply");
        assert!(
            matches!(
                err,
                MeshError::Empty {
                    vertices: 2,
                    faces: 0,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn truncated_binary_ply_is_a_parse_error() {
        let full = tetra_ply_le_float();
        assert!(ply(&full).is_ok());
        for len in 0..full.len() {
            let err = named(ply(&full[..len]), "test.ply");
            assert!(
                matches!(err, MeshError::Parse { .. }),
                "length {len}: {err}"
            );
        }
    }

    #[test]
    fn ply_header_problems_are_parse_errors() {
        let cases = [
            // no vertex element
            "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n\
             end_header\n"
                .to_owned(),
            // x is a list
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\n\
             property float y\nproperty float z\nend_header\n1 0 0 0\n"
                .to_owned(),
            // no z
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
             end_header\n0 0\n"
                .to_owned(),
            // float index list
            tetra_ascii_ply().replace(
                "list uchar int vertex_indices",
                "list uchar float vertex_indices",
            ),
            // no index list
            tetra_ascii_ply().replace("list uchar int vertex_indices", "list uchar int corners"),
            // both index list names
            tetra_ascii_ply().replace(
                "property list uchar int vertex_indices\n",
                "property list uchar int vertex_indices\nproperty list uchar int vertex_index\n",
            ),
            // not a PLY file
            tetra_obj(),
            // unknown format
            tetra_ascii_ply().replace("format ascii 1.0", "format utf16 1.0"),
            // bad number in the data
            tetra_ascii_ply().replace("3 0 1 2\n", "3 0 one 2\n"),
            // too few values on a line
            tetra_ascii_ply().replace("3 0 1 2\n", "3 0 1\n"),
        ];
        for (i, case) in cases.iter().enumerate() {
            let err = named(ply(case.as_bytes()), "test.ply");
            assert!(matches!(err, MeshError::Parse { .. }), "case {i}: {err}");
        }
    }

    #[test]
    fn ply_absurd_counts_fail_fast() {
        let mut binary = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n\
                           property float x\nproperty float y\nproperty float z\n\
                           element junk 18446744073709551615\nend_header\n"
            .to_vec();
        binary.extend([0_u8; 12]);
        let ascii = "ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\n\
                     property float y\nproperty float z\nend_header\n0 0 0\n";
        let big_list = {
            let header = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
                          property float x\nproperty float y\nproperty float z\nelement face 1\n\
                          property list uint int vertex_indices\nend_header\n";
            let mut b = Bin::new(header, Order::Little);
            for c in [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
                b.f32(c);
            }
            b.u32(u32::MAX);
            b.out
        };
        for bytes in [binary, ascii.as_bytes().to_vec(), big_list] {
            let err = named(ply(&bytes), "test.ply");
            assert!(matches!(err, MeshError::Parse { .. }), "{err}");
        }
    }

    #[test]
    fn obj_malformed_statements_are_parse_errors() {
        for text in [
            "v 0 0\nf 1 1 1\n",
            "v 0 0 x\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/3 2/1 3/1\n",
        ] {
            let err = named(obj(text), "test.obj");
            assert!(matches!(err, MeshError::Parse { .. }), "{text:?}: {err}");
        }
        let err = named(
            load_mesh_from_bytes(
                &[0xff, 0xfe, b'v', b'\n'],
                MeshFormat::Obj,
                MeshUnits::Metres,
                "bin",
            ),
            "bin",
        );
        assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    }

    #[test]
    fn obj_absurd_relative_indices_do_not_panic() {
        // tobj resolves these to indices near 2^63, where its arithmetic overflows (a panic in
        // builds with overflow checks, which the loader contains).
        let body = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n";
        for face in [
            "f 1/-9223372036854775807 2/1 3/1",
            "f 1//-9223372036854775807 2//1 3//1",
        ] {
            let err = named(obj(&format!("{body}{face}\n")), "test.obj");
            assert!(matches!(err, MeshError::Parse { .. }), "{face}: {err}");
        }
    }

    /// Deterministic xorshift bytes.
    fn noise(seed: u64, len: usize) -> Vec<u8> {
        let mut x = seed.max(1);
        (0..len)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 24) as u8
            })
            .collect()
    }

    #[test]
    fn corrupted_inputs_never_panic() {
        let originals: Vec<(Vec<u8>, MeshFormat)> = vec![
            (tetra_ply_le_float(), MeshFormat::Ply),
            (tetra_ascii_ply().into_bytes(), MeshFormat::Ply),
            (tetra_obj().into_bytes(), MeshFormat::Obj),
        ];
        for (original, format) in &originals {
            for seed in 1..400_u64 {
                let mut bytes = original.clone();
                let r = noise(seed, 8);
                for k in 0..(1 + r[0] as usize % 4) {
                    let at = (usize::from(r[1 + k]) * 7919 + seed as usize * 31) % bytes.len();
                    bytes[at] = r[5 + k % 3];
                }
                let _ = load_mesh_from_bytes(&bytes, *format, MeshUnits::Metres, "fuzz");
            }
            for seed in 1..50_u64 {
                let bytes = noise(seed, 300);
                let _ = load_mesh_from_bytes(&bytes, *format, MeshUnits::Metres, "fuzz");
                let mut prefixed = original[..original.len() / 2].to_vec();
                prefixed.extend(noise(seed, 200));
                let _ = load_mesh_from_bytes(&prefixed, *format, MeshUnits::Metres, "fuzz");
            }
        }
    }

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("dexrig_mesh_io_{}_{name}", std::process::id()))
    }

    #[test]
    fn load_mesh_reads_files_and_names_them() {
        let good = temp_path("tetra.OBJ");
        std::fs::write(&good, tetra_obj()).unwrap();
        let mesh = load_mesh(&good, MeshUnits::Metres);
        let bad = temp_path("nan.ply");
        std::fs::write(
            &bad,
            tetra_ascii_ply().replace("0.1 0 0 0 0 1", "0.1 0 0 x 0 1"),
        )
        .unwrap();
        let bad_result = load_mesh(&bad, MeshUnits::Metres);
        let _ = std::fs::remove_file(&good);
        let _ = std::fs::remove_file(&bad);
        assert_eq!(mesh.unwrap().faces(), &TETRA_FACES[..]);
        let err = named(bad_result, &bad.display().to_string());
        assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    }

    #[test]
    fn unknown_extension_and_missing_file() {
        let stl = Path::new("/nonexistent/dexrig/model.stl");
        let err = named(
            load_mesh(stl, MeshUnits::Metres),
            "/nonexistent/dexrig/model.stl",
        );
        assert!(matches!(err, MeshError::UnsupportedFormat { .. }), "{err}");
        let err = named(
            load_mesh(Path::new("no_extension"), MeshUnits::Metres),
            "no_extension",
        );
        assert!(matches!(err, MeshError::UnsupportedFormat { .. }), "{err}");

        let missing = Path::new("/nonexistent/dexrig/model.obj");
        let err = named(
            load_mesh(missing, MeshUnits::Metres),
            "/nonexistent/dexrig/model.obj",
        );
        assert!(matches!(err, MeshError::Io { .. }), "{err}");
    }

    fn round_trip_mesh(vertices: Vec<Vector3<f64>>) -> (Mesh, Mesh, String) {
        let mesh = Mesh::new(vertices, TETRA_FACES.to_vec(), "round trip").unwrap();
        let mut out = Vec::new();
        write_obj(&mesh, &mut out).unwrap();
        let back = load_mesh_from_bytes(&out, MeshFormat::Obj, MeshUnits::Metres, "back").unwrap();
        (mesh, back, String::from_utf8(out).unwrap())
    }

    #[test]
    fn write_obj_round_trips_f32_exact_values_exactly() {
        let v = |x: f32, y: f32, z: f32| Vector3::new(f64::from(x), f64::from(y), f64::from(z));
        let (mesh, back, text) = round_trip_mesh(vec![
            v(0.012_345_67, -0.2, 1.0e-7),
            v(0.3, 0.1, -0.7),
            v(-0.05, 0.45, 0.123_456_79),
            v(0.01, 0.02, 0.3),
        ]);
        assert!(text.starts_with('#'), "{text}");
        assert!(
            text.contains("\nf 1 2 3\n") && text.contains("\nf 2 4 3\n"),
            "{text}"
        );
        assert_eq!(back.faces(), mesh.faces());
        assert_eq!(back.vertices(), mesh.vertices());
    }

    #[test]
    fn write_obj_round_trips_f64_values() {
        let (mesh, back, _) = round_trip_mesh(vec![
            Vector3::new(0.1, -1.0 / 3.0, std::f64::consts::PI * 1e-2),
            Vector3::new(0.300_000_000_000_000_04, 0.2, -0.7),
            Vector3::new(-0.05, 0.45, 0.123_456_789_012_345_68),
            Vector3::new(1e-3, 2.5e-2, 0.3),
        ]);
        assert_eq!(back.faces(), mesh.faces());
        if tobj_parses_f64() {
            assert_eq!(back.vertices(), mesh.vertices());
        } else {
            // tobj without `use_f64` reads f32: equal to within f32 rounding.
            for (b, m) in back.vertices().iter().zip(mesh.vertices()) {
                for k in 0..3 {
                    let tol = m[k].abs() * f64::from(f32::EPSILON);
                    assert!((b[k] - m[k]).abs() <= tol, "{} vs {}", b[k], m[k]);
                }
            }
        }
    }

    fn ycb_dir() -> PathBuf {
        match std::env::var_os("DEXRIG_DATA") {
            Some(data) => PathBuf::from(data).join("ycb"),
            None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/ycb"),
        }
    }

    /// The YCB `.obj` files, sorted, or `None` (after saying so) if there are none.
    fn ycb_obj_paths() -> Option<Vec<PathBuf>> {
        let dir = ycb_dir();
        let mut paths: Vec<PathBuf> = match std::fs::read_dir(&dir) {
            Ok(entries) => entries
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| MeshFormat::from_path(p) == Some(MeshFormat::Obj))
                .collect(),
            Err(_) => Vec::new(),
        };
        if paths.is_empty() {
            // Under CI the data folder is part of the set-up: its absence is a failure.
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "CI=true but no YCB meshes at {} (../shared/data or $DEXRIG_DATA)",
                dir.display()
            );
            println!("skipping: YCB meshes not found at {}", dir.display());
            return None;
        }
        paths.sort();
        Some(paths)
    }

    /// Parses every YCB scan (without `Mesh::new`'s validation) and checks its size, indices
    /// and scale; prints how many faces validation would reject as degenerate.
    #[test]
    fn ycb_meshes_parse_with_16384_triangles_in_metres() {
        use super::super::{triangle_area, MIN_TRIANGLE_AREA_M2};
        let Some(paths) = ycb_obj_paths() else {
            return;
        };
        let mut failures = Vec::new();
        for path in &paths {
            let name = path.display().to_string();
            let bytes = std::fs::read(path).unwrap();
            let (vertices, faces) = match read_obj(&bytes, &name) {
                Ok(raw) => raw,
                Err(e) => {
                    failures.push(e.to_string());
                    continue;
                }
            };
            if faces.len() != 16_384 {
                failures.push(format!("{name}: {} triangles", faces.len()));
            }
            if let Some(v) = vertices.iter().find(|v| !v.iter().all(|c| c.is_finite())) {
                failures.push(format!("{name}: non-finite vertex {v}"));
            }
            if faces
                .iter()
                .flatten()
                .any(|&i| i as usize >= vertices.len())
            {
                failures.push(format!("{name}: face index out of range"));
                continue;
            }
            let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
            for v in &vertices {
                lo = lo.inf(v);
                hi = hi.sup(v);
            }
            let diagonal = (hi - lo).norm();
            if !(0.02..0.6).contains(&diagonal) {
                failures.push(format!("{name}: bounding-box diagonal {diagonal} m"));
            }
            let degenerate = faces
                .iter()
                .filter(|&&[a, b, c]| {
                    let p = |i: u32| &vertices[i as usize];
                    a == b
                        || b == c
                        || a == c
                        || triangle_area(p(a), p(b), p(c)) < MIN_TRIANGLE_AREA_M2
                })
                .count();
            println!(
                "{name}: {} vertices, {} triangles, diagonal {diagonal:.4} m, {degenerate} degenerate faces",
                vertices.len(),
                faces.len()
            );
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    /// Every YCB scan through `load_mesh_repaired`, validation included; the strict loader
    /// rejects exactly the scans whose repair dropped faces, naming the face.
    #[test]
    fn ycb_meshes_load_and_validate() {
        let Some(paths) = ycb_obj_paths() else {
            return;
        };
        let failures: Vec<String> = paths
            .iter()
            .filter_map(|path| match load_mesh_repaired(path, MeshUnits::Metres) {
                Ok((mesh, report)) if mesh.faces().len() + report.dropped_faces == 16_384 => {
                    match (report.dropped_faces, load_mesh(path, MeshUnits::Metres)) {
                        (0, Ok(_)) => None,
                        (n, Err(MeshError::DegenerateFace { .. })) if n > 0 => None,
                        (n, other) => Some(format!(
                            "{}: repair dropped {n} faces but strict load gave {other:?}",
                            path.display()
                        )),
                    }
                }
                Ok((mesh, _)) => Some(format!(
                    "{}: {} triangles",
                    path.display(),
                    mesh.faces().len()
                )),
                Err(e) => Some(e.to_string()),
            })
            .collect();
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }
}
