//! Planning with PP-CoT (feature `ppcot`): the simulator camera's first frame as the
//! global image, the scenario's instruction, a chat-completions endpoint.

use plotters::prelude::*;
use tonav::core::NavStep;
use tonav::hw::RgbdCamera;
use tonav::mission::{MissionError, PlannerKind};
use tonav::plan::{
    EndpointConfig, HttpBackend, ImageInput, NavPlanner, PlanLimits, PpCotPlanner, RequestConfig,
};
use tonav::sim::{Scenario, Sim};

fn io(path: &str, e: impl std::fmt::Display) -> MissionError {
    MissionError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// The global image: the base camera's view at the start pose, as a PNG file.
fn global_image(scenario: &Scenario) -> Result<ImageInput, MissionError> {
    let sim = Sim::new(scenario).map_err(|e| MissionError::device("simulator", &e))?;
    let mut camera = sim
        .camera()
        .map_err(|e| MissionError::device("simulator", &e))?;
    let frame = camera
        .capture()
        .map_err(|e| MissionError::device("camera", &e))?;
    let (w, h) = (frame.color.width(), frame.color.height());
    let path = std::env::temp_dir().join(format!("tonav-ppcot-{}.png", scenario.name));
    {
        let mut backend = BitMapBackend::new(&path, (w, h));
        for v in 0..h {
            for u in 0..w {
                if let Some([r, g, b]) = frame.color.pixel(u, v) {
                    let color = RGBColor(r, g, b).to_backend_color();
                    backend
                        .draw_pixel((u as i32, v as i32), color)
                        .map_err(|e| io("global image", e))?;
                }
            }
        }
        backend.present().map_err(|e| io("global image", e))?;
    }
    ImageInput::from_path(&path).map_err(|e| io("global image", e))
}

/// Plans `scenario`'s instruction with PP-CoT at `url` with `model`.
pub(crate) fn plan(
    scenario: &Scenario,
    url: &str,
    model: &str,
) -> Result<(Vec<NavStep>, PlannerKind), MissionError> {
    let image = global_image(scenario)?;
    let backend = HttpBackend::new(EndpointConfig::new(url))
        .map_err(|e| MissionError::Plan(e.to_string()))?;
    let planner = PpCotPlanner::new(backend, RequestConfig::new(model), PlanLimits::default())
        .map_err(|e| MissionError::Plan(e.to_string()))?;
    let outcome = planner
        .plan(&scenario.task.instruction, &image)
        .map_err(|e| MissionError::Plan(e.to_string()))?;
    Ok((
        outcome.plan.nav_steps(),
        PlannerKind::PpCot {
            model: model.to_owned(),
        },
    ))
}
