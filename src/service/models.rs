//! Which models the service holds, and which one a plan gets.
//!
//! The service holds a default model (`[model] path`) and any extras
//! (`[models]`). [`ModelSet::new`] checks the set once, at start-up: model ids
//! are unique (a plan names its model by id) and no two models are fine-tuned
//! for the same map (a request on it could go to either). [`ModelSet::select`]
//! is the one place a plan's model is chosen.

use crate::core::fingerprint::map_fingerprint;
use crate::core::Grid;
use crate::policy::observation::ObservationKind;
use crate::policy::{MapBinding, ModelMeta};
use crate::service::error::ApiError;
use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// One model, as `GET /v1/models` lists it and `GET /v1/model` shows the default.
#[derive(Clone, Debug, Serialize)]
pub struct ModelInfo {
    pub model_id: String,
    /// The file it was loaded from; none for a source without files (tests).
    pub path: Option<PathBuf>,
    /// The model a plan gets when it names none and no model is for its map.
    /// Set by the [`ModelSet`] that holds it: the set decides which is the default.
    pub default: bool,
    /// The map it was fine-tuned for; none for a general model.
    pub map: Option<MapBinding>,
    pub observation: ObservationKind,
    pub hidden: usize,
    pub view: usize,
    /// The file's metadata as written, plus what the source adds (parameter
    /// count, precision, path, engine settings).
    pub metadata: serde_json::Value,
}

impl ModelInfo {
    pub fn from_meta(meta: &ModelMeta, path: Option<&Path>, metadata: serde_json::Value) -> ModelInfo {
        ModelInfo {
            model_id: meta.model_id.clone(),
            path: path.map(Path::to_owned),
            default: false,
            map: meta.map.clone(),
            observation: meta.observation,
            hidden: meta.hidden,
            view: meta.view,
            metadata,
        }
    }

    /// How start-up errors name it: its file, else its id.
    fn origin(&self) -> String {
        match &self.path {
            Some(p) => p.display().to_string(),
            None => format!("model `{}`", self.model_id),
        }
    }
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum ModelSetError {
    #[error("no model is configured")]
    Empty,
    #[error("two models have the id `{model_id}`: {first} and {second}")]
    DuplicateId { model_id: String, first: String, second: String },
    #[error(
        "two models are fine-tuned for the same map ({name}, fingerprint {fingerprint}), so a request on it \
         could go to either: {first} and {second}"
    )]
    DuplicateMap { fingerprint: String, name: String, first: String, second: String },
}

/// A request named a model this server does not hold. The message points to
/// the list rather than holding it: it is echoed to whoever asked.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("unknown model {requested:?}; GET /v1/models lists them")]
pub struct UnknownModel {
    pub requested: String,
}

/// Longest requested id echoed back in the error.
const ECHO_LIMIT: usize = 100;

impl From<UnknownModel> for ApiError {
    fn from(e: UnknownModel) -> ApiError {
        let shown = UnknownModel { requested: e.requested.chars().take(ECHO_LIMIT).collect() };
        ApiError::unprocessable("unknown_model", "options.model", shown.to_string())
    }
}

/// Every model a server holds, and which is the default.
#[derive(Clone, Debug, Serialize)]
pub struct ModelList {
    /// The default model's id.
    pub default: String,
    /// Every model, the default first, then the extras as configured.
    pub models: Vec<ModelInfo>,
}

/// The models a source plans with: the default first, then the extras in
/// the order they were configured.
#[derive(Clone, Debug)]
pub struct ModelSet {
    models: Vec<ModelInfo>,
}

impl ModelSet {
    /// The first of `models` is the default.
    pub fn new(models: Vec<ModelInfo>) -> Result<ModelSet, ModelSetError> {
        if models.is_empty() {
            return Err(ModelSetError::Empty);
        }
        let models: Vec<ModelInfo> =
            models.into_iter().enumerate().map(|(i, m)| ModelInfo { default: i == 0, ..m }).collect();
        for (i, later) in models.iter().enumerate() {
            for earlier in &models[..i] {
                if earlier.model_id == later.model_id {
                    return Err(ModelSetError::DuplicateId {
                        model_id: later.model_id.clone(),
                        first: earlier.origin(),
                        second: later.origin(),
                    });
                }
                if let (Some(a), Some(b)) = (&earlier.map, &later.map) {
                    if a.fingerprint == b.fingerprint {
                        return Err(ModelSetError::DuplicateMap {
                            fingerprint: a.fingerprint.clone(),
                            name: a.name.clone(),
                            first: earlier.origin(),
                            second: later.origin(),
                        });
                    }
                }
            }
        }
        Ok(ModelSet { models })
    }

    /// A set of one model, the default (which cannot conflict with itself).
    pub fn single(model: ModelInfo) -> ModelSet {
        ModelSet { models: vec![ModelInfo { default: true, ..model }] }
    }

    pub fn default_model(&self) -> &ModelInfo {
        &self.models[0]
    }

    /// `GET /v1/models`' answer (and gRPC's `ListModels`).
    pub fn listing(&self) -> ModelList {
        ModelList { default: self.default_model().model_id.clone(), models: self.models.clone() }
    }

    /// Every model, the default first.
    pub fn all(&self) -> &[ModelInfo] {
        &self.models
    }

    /// Where `model_id` is in [`ModelSet::all`].
    pub fn position(&self, model_id: &str) -> Option<usize> {
        self.models.iter().position(|m| m.model_id == model_id)
    }

    /// The model a plan on `grid` runs on: the one `requested` names (on any
    /// map: the client chose it), else the one fine-tuned for this map, else
    /// the default. The map's fingerprint is computed only when some model is
    /// fine-tuned for a map.
    pub fn select(&self, requested: Option<&str>, grid: &Grid) -> Result<&ModelInfo, UnknownModel> {
        if let Some(id) = requested {
            return self.models.iter().find(|m| m.model_id == id).ok_or_else(|| UnknownModel { requested: id.into() });
        }
        if self.models.iter().any(|m| m.map.is_some()) {
            let fingerprint = map_fingerprint(grid);
            if let Some(m) = self.models.iter().find(|m| m.map.as_ref().is_some_and(|b| b.fingerprint == fingerprint)) {
                return Ok(m);
            }
        }
        Ok(self.default_model())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(walled: bool) -> Grid {
        Grid::new(3, 2, vec![true, !walled, true, true, true, true]).expect("grid")
    }

    fn model(id: &str, map: Option<&Grid>) -> ModelInfo {
        ModelInfo {
            model_id: id.into(),
            path: Some(PathBuf::from(format!("/models/{id}.safetensors"))),
            default: false,
            map: map.map(|g| MapBinding {
                fingerprint: map_fingerprint(g),
                name: "test.map".into(),
                width: g.width(),
                height: g.height(),
            }),
            observation: ObservationKind::Paper,
            hidden: 32,
            view: 11,
            metadata: serde_json::Value::Null,
        }
    }

    fn set() -> ModelSet {
        ModelSet::new(vec![model("general", None), model("other", None), model("walled", Some(&grid(true)))]).unwrap()
    }

    fn chosen(set: &ModelSet, requested: Option<&str>, walled: bool) -> String {
        set.select(requested, &grid(walled)).unwrap().model_id.clone()
    }

    #[test]
    fn an_explicit_id_wins_over_the_maps_model() {
        assert_eq!(chosen(&set(), Some("other"), true), "other");
        assert_eq!(chosen(&set(), Some("general"), true), "general");
        // And a fine-tuned model may be asked for on another map.
        assert_eq!(chosen(&set(), Some("walled"), false), "walled");
    }

    #[test]
    fn the_maps_model_wins_over_the_default() {
        assert_eq!(chosen(&set(), None, true), "walled");
    }

    #[test]
    fn no_match_is_the_default() {
        assert_eq!(chosen(&set(), None, false), "general");
        let s = set();
        assert!(s.default_model().default && s.all().iter().filter(|m| m.default).count() == 1);
    }

    #[test]
    fn a_default_fine_tuned_for_a_map_is_still_the_default_elsewhere() {
        let s = ModelSet::new(vec![model("walled", Some(&grid(true))), model("other", None)]).unwrap();
        assert_eq!(chosen(&s, None, true), "walled");
        assert_eq!(chosen(&s, None, false), "walled");
    }

    #[test]
    fn an_unknown_id_is_an_error_that_lists_nothing() {
        let e = set().select(Some("nope"), &grid(false)).unwrap_err();
        assert_eq!(e, UnknownModel { requested: "nope".into() });
        let api = ApiError::from(e);
        assert_eq!(api.status, axum::http::StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(api.body.code, "unknown_model");
        assert_eq!(api.body.field.as_deref(), Some("options.model"));
        assert_eq!(api.body.message, r#"unknown model "nope"; GET /v1/models lists them"#);
        // The echo is bounded and escaped.
        let long = format!("{}\n", "x".repeat(1000));
        let api = ApiError::from(set().select(Some(&long), &grid(false)).unwrap_err());
        assert!(api.body.message.len() < 200 && !api.body.message.contains('\n'), "{}", api.body.message);
    }

    #[test]
    fn duplicate_ids_and_maps_are_refused_naming_both_files() {
        let copy = ModelInfo { path: Some("/models/b-copy.safetensors".into()), ..model("b", None) };
        let e = ModelSet::new(vec![model("a", None), model("b", None), copy]).unwrap_err();
        assert!(matches!(e, ModelSetError::DuplicateId { ref model_id, .. } if model_id == "b"), "{e}");
        let text = e.to_string();
        assert!(text.contains("/models/b.safetensors") && text.contains("/models/b-copy.safetensors"), "{text}");
        let e = ModelSet::new(vec![model("a", Some(&grid(true))), model("b", Some(&grid(true)))]).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("/models/a.safetensors") && text.contains("/models/b.safetensors"), "{text}");
        assert!(text.contains(&map_fingerprint(&grid(true))), "{text}");
        assert_eq!(ModelSet::new(Vec::new()).unwrap_err(), ModelSetError::Empty);
        // Fine-tuned for different maps: fine.
        assert!(ModelSet::new(vec![model("a", Some(&grid(true))), model("b", Some(&grid(false)))]).is_ok());
    }
}
