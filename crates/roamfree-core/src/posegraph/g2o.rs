//! Reading and writing pose graphs in the g2o text format.
//!
//! ```text
//!   VERTEX_SE2      id x y θ
//!   EDGE_SE2        i j dx dy dθ  I11 I12 I13 I22 I23 I33
//!   VERTEX_SE3:QUAT id x y z qx qy qz qw
//!   EDGE_SE3:QUAT   i j dx dy dz qx qy qz qw  I11 … I16 I22 … I26 … I66
//!   FIX             id [id …]
//! ```
//!
//! * An edge (i, j) measures the pose of j in the frame of i (`Z ≈ X_i⁻¹ X_j`); i > j is allowed.
//! * The information matrix is given by its upper triangle, row by row, in the order (x, y, θ)
//!   or (x, y, z, rx, ry, rz) — translation first. [`Edge::information`] holds the full symmetric
//!   matrix in that order.
//! * **Quaternions are x y z w in the file** (scalar last) and **w x y z in roamfree**
//!   ([`Vertex::value`], [`Edge::measurement`]: `[x y z qw qx qy qz]`). They are normalized on
//!   reading; one whose norm is zero or off 1 by more than 1e-3 is refused (the files round to
//!   about 1e-6).
//! * SE(2) headings of vertices are wrapped to (−π, π] on reading; measured dθ are kept as given
//!   (the error wraps them).
//! * Lines starting with `#` and blank lines are ignored. `FIX` lines list vertices to hold
//!   fixed. Any other tag (landmarks, `PARAMS_*`, …) is **skipped and counted** per tag in
//!   [`G2oGraph::skipped`]: the caller decides whether to warn or refuse (the Python loader
//!   and the CLI report them). A file mixing SE(2) and SE(3) lines is refused.
//! * Malformed lines (wrong field count, a field that is not a finite number, a negative or
//!   fractional id) and inconsistent graphs (an edge to a vertex that has no `VERTEX` line, a
//!   self-loop, a vertex given twice, a file with no vertex) are errors naming the line.
//!
//! [`write`] writes vertices (with the values given), `FIX` lines and edges, numbers in Rust's
//! shortest round-trip form, so that read → write → read gives the same graph.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::DMatrix;

use crate::manifold::Domain;

/// 2-D or 3-D pose graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseKind {
    /// `VERTEX_SE2` / `EDGE_SE2`; poses `[x y θ]`.
    Planar,
    /// `VERTEX_SE3:QUAT` / `EDGE_SE3:QUAT`; poses `[x y z qw qx qy qz]`.
    Spatial,
}

impl PoseKind {
    pub fn domain(self) -> Domain {
        match self {
            PoseKind::Planar => Domain::SE2,
            PoseKind::Spatial => Domain::SE3,
        }
    }

    /// Tangent dimension (3 or 6), also the size of the information matrix.
    pub fn dim(self) -> usize {
        self.domain().tangent_dim()
    }

    /// Length of the translation part (2 or 3).
    pub fn translation_dim(self) -> usize {
        match self {
            PoseKind::Planar => 2,
            PoseKind::Spatial => 3,
        }
    }

    fn vertex_tag(self) -> &'static str {
        match self {
            PoseKind::Planar => "VERTEX_SE2",
            PoseKind::Spatial => "VERTEX_SE3:QUAT",
        }
    }

    fn edge_tag(self) -> &'static str {
        match self {
            PoseKind::Planar => "EDGE_SE2",
            PoseKind::Spatial => "EDGE_SE3:QUAT",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Vertex {
    pub id: usize,
    /// `[x y θ]` or `[x y z qw qx qy qz]`.
    pub value: Vec<f64>,
    /// 1-based line in the file it was read from (0 if built in memory).
    pub line: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    pub from: usize,
    pub to: usize,
    /// `[dx dy dθ]` or `[dx dy dz qw qx qy qz]`.
    pub measurement: Vec<f64>,
    /// Full symmetric information matrix, translation first.
    pub information: DMatrix<f64>,
    pub line: usize,
}

/// A pose graph as read from (or to be written to) a g2o file.
#[derive(Clone, Debug, PartialEq)]
pub struct G2oGraph {
    pub kind: PoseKind,
    /// In file order.
    pub vertices: Vec<Vertex>,
    pub edges: Vec<Edge>,
    /// Ids listed on `FIX` lines, in file order.
    pub fixed: Vec<usize>,
    /// Lines with tags this reader does not handle, counted per tag.
    pub skipped: BTreeMap<String, usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum G2oError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("{0}")]
    Graph(String),
}

fn line_error(line: usize, message: impl Into<String>) -> G2oError {
    G2oError::Line { line, message: message.into() }
}

/// Read a g2o file.
pub fn read(path: impl AsRef<Path>) -> Result<G2oGraph, G2oError> {
    let path = path.as_ref();
    let text =
        std::fs::read_to_string(path).map_err(|source| G2oError::Io { path: path.display().to_string(), source })?;
    parse(&text)
}

/// The numbers after the `ids` leading ids of a line, with the line's tag named in errors.
fn numbers(
    line: usize,
    tag: &str,
    fields: &[&str],
    ids: usize,
    expected: usize,
    names: &[&str],
) -> Result<Vec<f64>, G2oError> {
    if fields.len() != ids + expected {
        let what = if ids == 1 { "an id" } else { "two ids" };
        return Err(line_error(
            line,
            format!(
                "{tag}: expected {what} and {expected} numbers ({} fields), got {} fields",
                ids + expected,
                fields.len()
            ),
        ));
    }
    fields[ids..]
        .iter()
        .enumerate()
        .map(|(k, text)| {
            let name = names.get(k).copied().unwrap_or("information");
            match text.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(v) => Err(line_error(line, format!("{tag}: value {} ({name}) is {v}", k + 1))),
                Err(_) => Err(line_error(line, format!("{tag}: value {} ({name}) '{text}' is not a number", k + 1))),
            }
        })
        .collect()
}

fn id(line: usize, tag: &str, text: &str) -> Result<usize, G2oError> {
    text.parse::<usize>().map_err(|_| line_error(line, format!("{tag}: id '{text}' is not a non-negative integer")))
}

/// Full symmetric matrix from its upper triangle, row by row.
fn symmetric_from_upper(n: usize, upper: &[f64]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(n, n);
    let mut k = 0;
    for r in 0..n {
        for c in r..n {
            m[(r, c)] = upper[k];
            m[(c, r)] = upper[k];
            k += 1;
        }
    }
    m
}

/// `[x y z qx qy qz qw]` of the file → validated `[x y z qw qx qy qz]`.
fn spatial_pose(line: usize, tag: &str, v: &[f64]) -> Result<Vec<f64>, G2oError> {
    let core = [v[0], v[1], v[2], v[6], v[3], v[4], v[5]];
    Domain::SE3.validate(&core).map_err(|e| line_error(line, format!("{tag}: {e} (the file stores qx qy qz qw)")))
}

/// Parse the text of a g2o file.
pub fn parse(text: &str) -> Result<G2oGraph, G2oError> {
    let mut kind: Option<(PoseKind, usize)> = None;
    let mut vertices = Vec::new();
    let mut edges = Vec::new();
    let mut fixed = Vec::new();
    let mut skipped = BTreeMap::new();
    const SE2_NAMES: [&str; 3] = ["x", "y", "theta"];
    const SE3_NAMES: [&str; 7] = ["x", "y", "z", "qx", "qy", "qz", "qw"];
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let mut fields = raw.split_whitespace();
        let Some(tag) = fields.next() else { continue };
        if tag.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = fields.collect();
        let this_kind = match tag {
            "VERTEX_SE2" | "EDGE_SE2" => Some(PoseKind::Planar),
            "VERTEX_SE3:QUAT" | "EDGE_SE3:QUAT" => Some(PoseKind::Spatial),
            _ => None,
        };
        if let Some(k) = this_kind {
            match kind {
                None => kind = Some((k, line)),
                Some((first, first_line)) if first != k => {
                    return Err(line_error(
                        line,
                        format!(
                            "{tag} in a {} file (line {first_line} is {}): 2-D and 3-D poses cannot be mixed",
                            name(first),
                            first.vertex_tag()
                        ),
                    ))
                }
                _ => {}
            }
        }
        match tag {
            "VERTEX_SE2" => {
                let v = numbers(line, tag, &fields, 1, 3, &SE2_NAMES)?;
                let id = id(line, tag, fields[0])?;
                let value = Domain::SE2.validate(&v).map_err(|e| line_error(line, format!("{tag}: {e}")))?;
                vertices.push(Vertex { id, value, line });
            }
            "VERTEX_SE3:QUAT" => {
                let v = numbers(line, tag, &fields, 1, 7, &SE3_NAMES)?;
                let id = id(line, tag, fields[0])?;
                vertices.push(Vertex { id, value: spatial_pose(line, tag, &v)?, line });
            }
            "EDGE_SE2" | "EDGE_SE3:QUAT" => {
                let k = this_kind.expect("edge tags have a kind");
                let (n, measured) = (k.dim(), k.domain().ambient_dim());
                let names: &[&str] = if k == PoseKind::Planar { &SE2_NAMES } else { &SE3_NAMES };
                let count = measured + n * (n + 1) / 2;
                let v = numbers(line, tag, &fields, 2, count, names)?;
                let (from, to) = (id(line, tag, fields[0])?, id(line, tag, fields[1])?);
                if from == to {
                    return Err(line_error(line, format!("{tag} {from} {to}: an edge from a vertex to itself")));
                }
                let measurement = match k {
                    PoseKind::Planar => v[..3].to_vec(),
                    PoseKind::Spatial => spatial_pose(line, tag, &v[..7])?,
                };
                let information = symmetric_from_upper(n, &v[measured..]);
                edges.push(Edge { from, to, measurement, information, line });
            }
            "FIX" => {
                if fields.is_empty() {
                    return Err(line_error(line, "FIX: no vertex id"));
                }
                for f in &fields {
                    fixed.push(id(line, tag, f)?);
                }
            }
            other => *skipped.entry(other.to_string()).or_insert(0) += 1,
        }
    }
    let Some((kind, _)) = kind else {
        return Err(G2oError::Graph(
            "no VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT or EDGE_SE3:QUAT line: not a pose graph".into(),
        ));
    };
    let graph = G2oGraph { kind, vertices, edges, fixed, skipped };
    check_references(&graph)?;
    Ok(graph)
}

fn name(kind: PoseKind) -> &'static str {
    match kind {
        PoseKind::Planar => "2-D",
        PoseKind::Spatial => "3-D",
    }
}

/// Every edge and `FIX` names a vertex that has exactly one `VERTEX` line.
fn check_references(graph: &G2oGraph) -> Result<(), G2oError> {
    if graph.vertices.is_empty() {
        return Err(G2oError::Graph(format!(
            "no {} line: the file has {} edges but no initial values; roamfree needs a VERTEX line per pose \
             (compute an initialization first, e.g. chordal, or chain the odometry)",
            graph.kind.vertex_tag(),
            graph.edges.len()
        )));
    }
    let mut lines: HashMap<usize, usize> = HashMap::with_capacity(graph.vertices.len());
    for v in &graph.vertices {
        if let Some(first) = lines.insert(v.id, v.line) {
            return Err(line_error(v.line, format!("vertex {} is given twice (first at line {first})", v.id)));
        }
    }
    for e in &graph.edges {
        for id in [e.from, e.to] {
            if !lines.contains_key(&id) {
                let tag = graph.kind.edge_tag();
                return Err(line_error(e.line, format!("{tag} {} {}: vertex {id} has no VERTEX line", e.from, e.to)));
            }
        }
    }
    if let Some(id) = graph.fixed.iter().find(|id| !lines.contains_key(id)) {
        return Err(G2oError::Graph(format!("FIX {id}: vertex {id} has no VERTEX line")));
    }
    Ok(())
}

/// The g2o text of `graph`, with `values[k]` written for `graph.vertices[k]` (pass the
/// vertices' own values to write the graph as read).
pub fn to_string(graph: &G2oGraph, values: &[Vec<f64>]) -> String {
    assert_eq!(values.len(), graph.vertices.len(), "one value per vertex");
    let mut out = String::new();
    let tag = graph.kind.vertex_tag();
    for (v, x) in graph.vertices.iter().zip(values) {
        let _ = write!(out, "{tag} {}", v.id);
        write_pose(&mut out, graph.kind, x);
        out.push('\n');
    }
    if !graph.fixed.is_empty() {
        out.push_str("FIX");
        for id in &graph.fixed {
            let _ = write!(out, " {id}");
        }
        out.push('\n');
    }
    let tag = graph.kind.edge_tag();
    for e in &graph.edges {
        let _ = write!(out, "{tag} {} {}", e.from, e.to);
        write_pose(&mut out, graph.kind, &e.measurement);
        let n = e.information.nrows();
        for r in 0..n {
            for c in r..n {
                let _ = write!(out, " {}", e.information[(r, c)]);
            }
        }
        out.push('\n');
    }
    out
}

/// ` x y θ` or ` x y z qx qy qz qw` (the file's quaternion order).
fn write_pose(out: &mut String, kind: PoseKind, x: &[f64]) {
    let order: &[usize] = match kind {
        PoseKind::Planar => &[0, 1, 2],
        PoseKind::Spatial => &[0, 1, 2, 4, 5, 6, 3],
    };
    for &k in order {
        let _ = write!(out, " {}", x[k]);
    }
}

/// Write `graph` with `values` (see [`to_string`]) to `path`.
pub fn write(path: impl AsRef<Path>, graph: &G2oGraph, values: &[Vec<f64>]) -> Result<(), G2oError> {
    let path = path.as_ref();
    std::fs::write(path, to_string(graph, values))
        .map_err(|source| G2oError::Io { path: path.display().to_string(), source })
}
