//! Reading and writing 2D g2o pose graphs (`VERTEX_SE2`, `EDGE_SE2`).
//!
//! `EDGE_SE2 i j dx dy dθ I11 I12 I13 I22 I23 I33` carries the upper triangle of the information
//! matrix row by row. Files without vertices (e.g. Olson's `manhattan.g2o`) are initialised by
//! chaining the odometry edges `(i, i+1)` from the identity at the smallest id.

use crate::{BetweenFactor, FactorGraph, GraphError, Key, Matrix, NoiseModel, Values};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use touchtrack_geometry::Pose2;

/// One `EDGE_SE2`.
#[derive(Clone, Debug, PartialEq)]
pub struct G2oEdge {
    /// From-vertex id.
    pub from: u64,
    /// To-vertex id.
    pub to: u64,
    /// Measured `x_from⁻¹ · x_to`.
    pub measured: Pose2,
    /// Information matrix (3×3, symmetric).
    pub information: Matrix,
}

impl G2oEdge {
    /// The edge as a factor: `BetweenFactor(from, to)` with its information as the noise.
    pub fn factor(&self) -> Result<BetweenFactor, GraphError> {
        let noise = NoiseModel::from_information(&self.information)?;
        BetweenFactor::new(Key(self.from), Key(self.to), self.measured, noise)
    }
}

/// A 2D pose graph as stored in a g2o file.
#[derive(Clone, Debug, Default)]
pub struct G2oGraph {
    /// Vertex poses by id (chained from odometry if the file had none).
    pub vertices: BTreeMap<u64, Pose2>,
    /// Edges in file order.
    pub edges: Vec<G2oEdge>,
    /// True when the vertices were made by chaining odometry (the file had no `VERTEX_SE2`).
    pub chained: bool,
    /// Lines with tags other than `VERTEX_SE2` / `EDGE_SE2`, skipped, by tag.
    pub skipped: BTreeMap<String, usize>,
}

/// Largest coordinate accepted in a pose (m): beyond it, squares overflow long before a
/// solver can say why.
pub const MAX_COORDINATE: f64 = 1e9;
/// Largest information entry accepted: beyond it, the linear system is numerically singular.
pub const MAX_INFORMATION: f64 = 1e18;

/// A token as it may appear in a message: at most 40 characters.
fn cut(token: &str) -> String {
    if token.chars().count() <= 40 {
        return format!("{token:?}");
    }
    let head: String = token.chars().take(40).collect();
    format!("{head:?}… ({} bytes)", token.len())
}

fn parse_fields(
    path: &Path,
    line_no: usize,
    tag: &str,
    fields: &[&str],
    want: usize,
) -> Result<Vec<f64>, GraphError> {
    let err = |problem: String| GraphError::Parse {
        path: path.to_path_buf(),
        line: line_no,
        problem,
    };
    if fields.len() < want {
        return Err(err(format!(
            "{tag} needs {want} numbers, found {} (truncated line?)",
            fields.len()
        )));
    }
    if fields.len() > want {
        return Err(err(format!(
            "{tag} needs {want} numbers, found {}",
            fields.len()
        )));
    }
    fields
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let v: f64 = f
                .parse()
                .map_err(|_| err(format!("{tag} field {} is not a number: {}", i + 1, cut(f))))?;
            if !v.is_finite() {
                return Err(err(format!(
                    "{tag} field {} is not finite: {}",
                    i + 1,
                    cut(f)
                )));
            }
            Ok(v)
        })
        .collect()
}

fn check_pose(path: &Path, line_no: usize, tag: &str, v: &[f64]) -> Result<(), GraphError> {
    match v.iter().position(|x| x.abs() > MAX_COORDINATE) {
        Some(i) => Err(GraphError::Parse {
            path: path.to_path_buf(),
            line: line_no,
            problem: format!(
                "{tag}: pose value {:e} is out of range (|value| ≤ {MAX_COORDINATE:e})",
                v[i]
            ),
        }),
        None => Ok(()),
    }
}

fn parse_error(path: &Path, line: usize, problem: String) -> GraphError {
    GraphError::Parse {
        path: path.to_path_buf(),
        line,
        problem,
    }
}

/// An `EDGE_SE2 from to dx dy dθ I11 I12 I13 I22 I23 I33` line's fields.
fn parse_edge(path: &Path, line_no: usize, rest: &[&str]) -> Result<G2oEdge, GraphError> {
    let tag = "EDGE_SE2";
    if rest.len() < 2 {
        return Err(parse_error(
            path,
            line_no,
            "EDGE_SE2 without two vertex ids".into(),
        ));
    }
    let from = parse_id(path, line_no, tag, rest[0])?;
    let to = parse_id(path, line_no, tag, rest[1])?;
    let v = parse_fields(path, line_no, tag, &rest[2..], 9)?;
    check_pose(path, line_no, tag, &v[..3])?;
    if let Some(x) = v[3..].iter().find(|x| x.abs() > MAX_INFORMATION) {
        return Err(parse_error(
            path,
            line_no,
            format!(
                "information entry {x:e} is out of range (|I| ≤ {MAX_INFORMATION:e}; \
                 larger makes the linear system numerically singular)"
            ),
        ));
    }
    let information = Matrix::from_row_slice(
        3,
        3,
        &[v[3], v[4], v[5], v[4], v[6], v[7], v[5], v[7], v[8]],
    );
    if from == to {
        return Err(parse_error(
            path,
            line_no,
            format!("edge from vertex {from} to itself"),
        ));
    }
    NoiseModel::from_information(&information)
        .map_err(|e| parse_error(path, line_no, format!("edge {from}–{to}: {e}")))?;
    Ok(G2oEdge {
        from,
        to,
        measured: Pose2::new(v[0], v[1], v[2]),
        information,
    })
}

fn parse_id(path: &Path, line_no: usize, tag: &str, s: &str) -> Result<u64, GraphError> {
    s.parse::<u64>().map_err(|_| GraphError::Parse {
        path: path.to_path_buf(),
        line: line_no,
        problem: format!("{tag}: vertex id {} is not a non-negative integer", cut(s)),
    })
}

/// Largest g2o file [`G2oGraph::read`] accepts (bytes); it is held in memory whole.
pub const MAX_G2O_BYTES: u64 = 2 << 30;

impl G2oGraph {
    /// Reads a g2o file (a regular file of at most [`MAX_G2O_BYTES`]).
    pub fn read(path: &Path) -> Result<G2oGraph, GraphError> {
        let text =
            touchtrack_io::read_input_text(path, MAX_G2O_BYTES).map_err(|e| GraphError::Io {
                path: path.to_path_buf(),
                source: e.into_io(),
            })?;
        Self::parse(&text, path)
    }

    /// Parses g2o text; `path` is used in error messages.
    pub fn parse(text: &str, path: &Path) -> Result<G2oGraph, GraphError> {
        let mut g = G2oGraph::default();
        // A UTF-8 byte-order mark (some editors write one) is not part of the first tag.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        for (i, line) in text.lines().enumerate() {
            let line_no = i + 1;
            let mut it = line.split_whitespace();
            let Some(tag) = it.next() else { continue };
            if tag.starts_with('#') {
                continue;
            }
            let rest: Vec<&str> = it.collect();
            match tag {
                "VERTEX_SE2" => g.parse_vertex(path, line_no, &rest)?,
                "EDGE_SE2" => g.edges.push(parse_edge(path, line_no, &rest)?),
                other => {
                    let tag: String = other.chars().take(40).collect();
                    *g.skipped.entry(tag).or_insert(0) += 1
                }
            }
        }
        if g.edges.is_empty() && g.vertices.is_empty() {
            return Err(GraphError::InvalidFile {
                path: path.to_path_buf(),
                problem: "no VERTEX_SE2 or EDGE_SE2 lines".into(),
            });
        }
        if g.vertices.is_empty() {
            g.chain_odometry(path)?;
        } else {
            g.check_edge_vertices(path)?;
        }
        Ok(g)
    }

    /// A `VERTEX_SE2 id x y θ` line's fields.
    fn parse_vertex(
        &mut self,
        path: &Path,
        line_no: usize,
        rest: &[&str],
    ) -> Result<(), GraphError> {
        let tag = "VERTEX_SE2";
        if rest.is_empty() {
            return Err(parse_error(
                path,
                line_no,
                "VERTEX_SE2 without an id".into(),
            ));
        }
        let id = parse_id(path, line_no, tag, rest[0])?;
        let v = parse_fields(path, line_no, tag, &rest[1..], 3)?;
        check_pose(path, line_no, tag, &v)?;
        if self
            .vertices
            .insert(id, Pose2::new(v[0], v[1], v[2]))
            .is_some()
        {
            return Err(parse_error(
                path,
                line_no,
                format!("vertex {id} defined twice"),
            ));
        }
        Ok(())
    }

    /// Every edge must join two vertices of the file.
    fn check_edge_vertices(&self, path: &Path) -> Result<(), GraphError> {
        let has = |id: &u64| self.vertices.contains_key(id);
        let Some(e) = self.edges.iter().find(|e| !has(&e.from) || !has(&e.to)) else {
            return Ok(());
        };
        let missing = if has(&e.from) { e.to } else { e.from };
        Err(GraphError::InvalidFile {
            path: path.to_path_buf(),
            problem: format!(
                "edge {}–{} refers to vertex {missing}, which has no VERTEX_SE2 line",
                e.from, e.to
            ),
        })
    }

    /// Initial poses by composing the odometry edges `(i, i+1)` from the smallest id.
    fn chain_odometry(&mut self, path: &Path) -> Result<(), GraphError> {
        let mut odometry: BTreeMap<u64, Pose2> = BTreeMap::new();
        let mut ids = std::collections::BTreeSet::new();
        for e in &self.edges {
            ids.insert(e.from);
            ids.insert(e.to);
            if e.to == e.from + 1 {
                odometry.entry(e.from).or_insert(e.measured);
            }
        }
        let first = *ids.iter().next().expect("edges exist");
        let last = *ids.iter().next_back().expect("edges exist");
        let mut pose = Pose2::identity();
        self.vertices.insert(first, pose);
        for id in first..last {
            let step = odometry.get(&id).ok_or_else(|| GraphError::InvalidFile {
                path: path.to_path_buf(),
                problem: format!("no VERTEX_SE2 lines and no odometry edge {id}–{}: cannot chain an initial guess", id + 1),
            })?;
            pose = pose.compose(step);
            self.vertices.insert(id + 1, pose);
        }
        self.chained = true;
        Ok(())
    }

    /// The graph's factors (one `BetweenFactor` per edge; keys are the vertex ids) and values.
    pub fn to_factor_graph(&self) -> Result<(FactorGraph, Values), GraphError> {
        let mut graph = FactorGraph::new();
        for e in &self.edges {
            graph.add(e.factor()?);
        }
        let mut values = Values::new();
        for (&id, &p) in &self.vertices {
            values.insert(Key(id), p);
        }
        Ok((graph, values))
    }

    /// Total number of skipped lines.
    pub fn skipped_lines(&self) -> usize {
        self.skipped.values().sum()
    }

    /// Writes the graph with vertex poses taken from `values` (falling back to the stored
    /// vertices), atomically: a temporary file beside `path`, then a rename.
    pub fn write(
        &self,
        path: &Path,
        values: Option<&Values>,
        overwrite: touchtrack_io::Overwrite,
    ) -> Result<(), GraphError> {
        let io = |source| GraphError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut out = Vec::new();
        for (&id, &p) in &self.vertices {
            let p = values.and_then(|v| v.pose2(Key(id))).unwrap_or(p);
            writeln!(
                out,
                "VERTEX_SE2 {id} {:.17e} {:.17e} {:.17e}",
                p.x, p.y, p.theta
            )
            .map_err(io)?;
        }
        for e in &self.edges {
            let m = &e.measured;
            let i = &e.information;
            writeln!(
                out,
                "EDGE_SE2 {} {} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
                e.from, e.to, m.x, m.y, m.theta, i[(0, 0)], i[(0, 1)], i[(0, 2)], i[(1, 1)], i[(1, 2)], i[(2, 2)]
            )
            .map_err(io)?;
        }
        Ok(touchtrack_io::write_file(path, &out, overwrite)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.g2o")
    }

    #[test]
    fn parses_and_round_trips() {
        let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\nEDGE_SE2 0 1 1 0 0.1 100 0 0 100 0 1000\nFIX 0\n";
        let g = G2oGraph::parse(text, p()).unwrap();
        assert_eq!(g.vertices.len(), 2);
        assert_eq!(g.edges.len(), 1);
        assert_eq!(g.skipped_lines(), 1);
        let dir = std::env::temp_dir().join(format!("tt-g2o-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("out.g2o");
        g.write(&f, None, touchtrack_io::Overwrite::Refuse).unwrap();
        let back = G2oGraph::read(&f).unwrap();
        assert_eq!(back.vertices, g.vertices);
        assert_eq!(back.edges, g.edges);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn chains_odometry_without_vertices() {
        let text = "EDGE_SE2 0 1 1 0 1.5707963267948966 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 0 2 1 1 1.57 1 0 0 1 0 1\n";
        let g = G2oGraph::parse(text, p()).unwrap();
        assert!(g.chained);
        let v2 = g.vertices[&2];
        assert!((v2.x - 1.0).abs() < 1e-12 && (v2.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_line() {
        let cases = [
            ("VERTEX_SE2 0 0 0\n", ":1:"),
            ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", ":2:"),
            ("VERTEX_SE2 0 0 nan 0\n", "not finite"),
            ("VERTEX_SE2 0 0 inf 0\n", "not finite"),
            ("VERTEX_SE2 0 0 abc 0\n", "not a number"),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n",
                "positive definite",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 5 1 0 0 1 0 0 1 0 1\n",
                "vertex 5",
            ),
            ("EDGE_SE2 0 2 1 0 0 1 0 0 1 0 1\n", "odometry"),
            ("", "no VERTEX_SE2"),
            ("VERTEX_SE2 -1 0 0 0\n", "vertex id"),
        ];
        for (text, want) in cases {
            let e = G2oGraph::parse(text, p()).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("test.g2o"), "{text:?} → {e}");
        }
    }
}
