use super::*;

fn env(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

#[test]
fn defaults_parse_and_pass_their_checks() {
    let s = Settings::defaults();
    assert_eq!(s.listen_addr().unwrap().port(), 8080);
    assert!(s.ops_addr().unwrap().is_none());
    assert!(s.server.auth_token.is_empty());
}

#[test]
fn a_reachable_address_without_a_token_is_refused_unless_said_on_purpose() {
    let open = |extra: &[(&str, &str)]| {
        let mut pairs = vec![("HIMAP_SERVER__LISTEN", "0.0.0.0:8080"), ("HIMAP_SERVER__GRPC_LISTEN", "")];
        pairs.extend_from_slice(extra);
        Settings::layered(None, env(&pairs))
    };
    match open(&[]) {
        Err(ConfigError::Invalid { key, message }) => {
            assert_eq!(key, "server.auth_token");
            assert!(message.contains("0.0.0.0:8080"), "{message}");
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
    assert!(open(&[("HIMAP_SERVER__AUTH_TOKEN", "s3cret")]).is_ok());
    assert!(open(&[("HIMAP_SERVER__AUTH", "none")]).is_ok());
    let both = open(&[("HIMAP_SERVER__AUTH", "none"), ("HIMAP_SERVER__AUTH_TOKEN", "s3cret")]);
    assert!(matches!(both, Err(ConfigError::Invalid { key: "server.auth", .. })));
    // gRPC alone on a reachable address counts too; loopback needs no token.
    let grpc = Settings::layered(None, env(&[("HIMAP_SERVER__GRPC_LISTEN", "[::]:50051")]));
    assert!(matches!(grpc, Err(ConfigError::Invalid { key: "server.auth_token", .. })));
    assert!(Settings::layered(None, env(&[("HIMAP_SERVER__LISTEN", "[::1]:8080")])).is_ok());
}

/// `[defaults]` in config/default.toml documents the planner's defaults;
/// the two must not drift apart.
#[test]
fn the_documented_defaults_are_the_planners() {
    use crate::planner::{PlanSettings, DEFAULT_MODE};
    let s = Settings::defaults();
    let d = PlanSettings::default();
    assert_eq!(s.defaults.mode, DEFAULT_MODE);
    assert_eq!(s.defaults.tau as f32, d.temperature);
    assert_eq!(s.defaults.history, d.history);
    assert_eq!(s.defaults.prevent_revisit, d.history > 0);
    assert_eq!(s.defaults.finished_as_obstacles, d.finished_as_obstacles);
    assert_eq!(d.max_steps, None, "the step limit is the map's (planner::step_limit), no fixed default");
}

#[test]
fn file_then_environment_override_the_defaults() {
    let file = "[limits]\nmax_live_plans = 3\n[server]\nlisten = \"127.0.0.1:9000\"\n";
    let s = Settings::layered(
        Some(("test.toml", file)),
        env(&[
            ("HIMAP_SERVER__LISTEN", "127.0.0.1:0"),
            ("HIMAP_WORKERS__CROSS_PLAN_BATCHING", "false"),
            ("HIMAP_DEFAULTS__TAU", "1.5"),
            ("HIMAP_SERVER__AUTH_TOKEN", "s3cret"),
            ("OTHER_VAR", "ignored"),
        ]),
    )
    .unwrap();
    assert_eq!(s.limits.max_live_plans, 3);
    assert_eq!(s.listen_addr().unwrap().port(), 0);
    assert!(!s.workers.cross_plan_batching);
    assert_eq!(s.defaults.tau, 1.5);
    assert_eq!(s.server.auth_token.expose(), "s3cret");
    assert!(!format!("{s:?}").contains("s3cret"));
}

#[test]
fn unknown_keys_and_bad_values_are_errors() {
    assert!(Settings::layered(Some(("f", "[limits]\nmax_plans = 1\n")), env(&[])).is_err());
    assert!(Settings::layered(Some(("f", "[nope]\nx = 1\n")), env(&[])).is_err());
    let e = Settings::layered(None, env(&[("HIMAP_LIMITS__NOPE", "1")])).unwrap_err();
    assert!(e.to_string().contains("HIMAP_LIMITS__NOPE"), "{e}");
    assert!(Settings::layered(None, env(&[("HIMAP_LIMITS__MAX_AGENTS", "many")])).is_err());
    assert!(Settings::layered(None, env(&[("HIMAP_SERVER__LISTEN", "nowhere")])).is_err());
    assert!(Settings::layered(None, env(&[("HIMAP_LIMITS__MAX_LIVE_PLANS", "0")])).is_err());
}

#[test]
fn extra_models_come_from_a_file_or_the_environment() {
    let s = Settings::defaults();
    assert!(s.models.dir.as_os_str().is_empty() && s.models.paths.is_empty());
    let file = "[models]\ndir = \"/models\"\npaths = [\"a.safetensors\"]\n";
    let s = Settings::layered(Some(("f", file)), env(&[])).unwrap();
    assert_eq!(s.models.dir, Path::new("/models"));
    assert_eq!(s.models.paths, [PathBuf::from("a.safetensors")]);
    let s = Settings::layered(
        Some(("f", file)),
        env(&[("HIMAP_MODELS__DIR", "/other"), ("HIMAP_MODELS__PATHS", "x.safetensors, /m/y.safetensors,")]),
    )
    .unwrap();
    assert_eq!(s.models.dir, Path::new("/other"));
    assert_eq!(s.models.paths, [PathBuf::from("x.safetensors"), PathBuf::from("/m/y.safetensors")]);
    let s = Settings::layered(Some(("f", file)), env(&[("HIMAP_MODELS__PATHS", "")])).unwrap();
    assert!(s.models.paths.is_empty());
}

#[test]
fn model_files_are_the_default_then_the_dir_by_name_then_the_paths_each_once() {
    let dir = std::env::temp_dir().join(format!("himap-config-models-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("nested.safetensors")).unwrap();
    for name in ["b.safetensors", "a.safetensors", "notes.txt", "c.safetensors.part"] {
        std::fs::write(dir.join(name), b"").unwrap();
    }
    let mut s = Settings::defaults();
    s.model.path = dir.join("b.safetensors");
    s.models.dir = dir.clone();
    s.models.paths = vec![dir.join("missing.safetensors"), dir.join("./a.safetensors")];
    let files = s.model_files().unwrap();
    assert_eq!(files, [dir.join("b.safetensors"), dir.join("a.safetensors"), dir.join("missing.safetensors")]);
    s.models.dir = dir.join("no-such-dir");
    let e = s.model_files().unwrap_err();
    assert!(e.to_string().contains("no-such-dir"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
