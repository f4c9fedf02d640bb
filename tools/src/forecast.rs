//! What a forecast is, whoever made it (a model through the core, or a baseline): the modes of every forecast agent
//! of one scene. `predict` makes them, `eval` scores them, `plot` draws them.

use crate::dataset::Kind;

/// One forecast trajectory.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Mode {
    /// World positions for frames 20..49, m.
    pub trajectory: Vec<[f64; 2]>,
    /// The model's predicted endpoint displacement error, m (`None` for a baseline, which predicts none).
    pub displacement: Option<f64>,
    /// The model's probability of this mode (that it is the best of the K; the modes' values sum to 1): the
    /// core's [`tpcn::AgentForecast::prob`]. `None` for a baseline and for a model without mode scores
    /// ([`tpcn::Config::mode_scores`]), which predict none.
    pub probability: Option<f64>,
}

/// The forecast of one agent.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AgentForecast {
    /// Index of the instance in the scene.
    pub instance: usize,
    /// Track id.
    pub track: i64,
    /// `target` or `agent`.
    #[serde(serialize_with = "kind_name")]
    pub kind: Kind,
    /// Modes, best first.
    pub modes: Vec<Mode>,
}

fn kind_name<S: serde::Serializer>(k: &Kind, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(match k {
        Kind::Target => "target",
        Kind::Agent => "agent",
        Kind::Lane => "lane",
    })
}

/// The forecasts of one scene: the target first, then the other agents in scene order.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SceneForecast {
    /// One entry per forecast agent.
    pub agents: Vec<AgentForecast>,
}

impl SceneForecast {
    /// The target's forecast.
    pub fn target(&self) -> Option<&AgentForecast> {
        self.agents.iter().find(|a| a.kind == Kind::Target)
    }
}
