//! Levenberg-Marquardt damping variants against Gauss-Newton on one g2o file (a diagnostic).
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::{
    GaussNewton, GaussNewtonParams, Key, LevenbergMarquardt, LevenbergMarquardtParams, NoiseModel,
    Optimizer, PriorFactor,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: lm_variants FILE.g2o")?;
    let g2o = G2oGraph::read(std::path::Path::new(&path))?;
    let (mut graph, values) = g2o.to_factor_graph()?;
    let (&first, &pose) = g2o.vertices.iter().next().ok_or("no vertices")?;
    graph.add(PriorFactor::new(
        Key(first),
        pose,
        NoiseModel::isotropic(3, 1e-6)?,
    )?);
    let gn = GaussNewton::new(GaussNewtonParams::default()).optimize(&graph, &values)?;
    println!("gn   {:.6} in {} its", gn.final_error, gn.iterations.len());
    for diag in [false, true] {
        let p = LevenbergMarquardtParams {
            diagonal_damping: diag,
            ..Default::default()
        };
        let r = LevenbergMarquardt::new(p).optimize(&graph, &values)?;
        println!(
            "lm diag={diag} {:.6} in {} its",
            r.final_error,
            r.iterations.len()
        );
        let polish = GaussNewton::new(GaussNewtonParams::default()).optimize(&graph, &r.values)?;
        println!(
            "  then gn {:.6} in {} its: {:?}",
            polish.final_error,
            polish.iterations.len(),
            polish
                .iterations
                .iter()
                .map(|i| i.error)
                .collect::<Vec<_>>()
        );
    }
    Ok(())
}
