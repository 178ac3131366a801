//! The subset of ROS 2's `--ros-args` a launch file or a robot engineer passes to a node:
//! `-r from:=to` remaps a topic, `-r __ns:=/name` and `-r __node:=name` place and name the node,
//! `-p name:=value` sets a parameter (a YAML value), `--params-file FILE.yaml` reads parameters
//! in ROS 2's own layout (`/**:` or `<node>:` or `/<ns>/<node>:`, then `ros__parameters:`).
//! Parameters are the keys of the TOML file (`limits.max_step_rad` or a nested `limits:` map).
//! Names resolve as ROS 2 resolves them: a relative topic joins the node's namespace, an
//! absolute one stays, and a remap matches the resolved name.

use crate::error::NodeError;
use crate::params::Params;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// `--ros-args` as given, parsed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosArgs {
    pub namespace: Option<String>,
    pub node_name: Option<String>,
    /// `(from, to)`, in order: the first that matches a name wins.
    pub remaps: Vec<(String, String)>,
    /// `(name, YAML value)` from `-p`, in order.
    pub params: Vec<(String, String)>,
    pub params_files: Vec<PathBuf>,
}

fn bad(arg: &str, fix: &str) -> NodeError {
    NodeError::param("--ros-args", arg, fix.to_string())
}

/// `name:=value` of a `-r` or `-p`.
fn assignment<'a>(flag: &str, arg: &'a str) -> Result<(&'a str, &'a str), NodeError> {
    match arg.split_once(":=") {
        Some((name, value)) if !name.is_empty() => Ok((name, value)),
        _ => Err(bad(&format!("{flag} {arg}"), "write NAME:=VALUE")),
    }
}

impl RosArgs {
    /// Parses the words after `--ros-args` (up to `--`).
    pub fn parse(words: &[String]) -> Result<RosArgs, NodeError> {
        let mut out = RosArgs::default();
        let mut words = words.iter();
        while let Some(flag) = words.next() {
            let mut value = || {
                words
                    .next()
                    .ok_or_else(|| bad(flag, "give it a value (e.g. -r from:=to, -p name:=value)"))
            };
            match flag.as_str() {
                "-r" | "--remap" => {
                    let arg = value()?;
                    let (from, to) = assignment(flag, arg)?;
                    match from {
                        "__ns" => out.namespace = Some(to.to_string()),
                        "__node" | "__name" => out.node_name = Some(to.to_string()),
                        _ if from.contains(':') && !from.starts_with("rostopic://") => {
                            return Err(bad(arg, "node-specific remaps (node:from:=to) are not supported; drop the node prefix"))
                        }
                        _ => out.remaps.push((from.to_string(), to.to_string())),
                    }
                }
                "-p" | "--param" => {
                    let (name, v) = assignment(flag, value()?)?;
                    out.params.push((name.to_string(), v.to_string()));
                }
                "--params-file" => out.params_files.push(PathBuf::from(value()?)),
                other => {
                    return Err(bad(
                        other,
                        "supported: -r from:=to, -r __ns:=/ns, -r __node:=name, -p name:=value, --params-file FILE.yaml",
                    ))
                }
            }
        }
        Ok(out)
    }

    /// `p` with these arguments applied: parameter files in order, then `-p`, then the node's
    /// namespace and name, then every topic resolved and remapped.
    pub fn apply(&self, p: Params) -> Result<Params, NodeError> {
        let mut p = p;
        for file in &self.params_files {
            p = params_file(file, p, self.node_name.as_deref(), self.namespace.as_deref())?;
        }
        for (name, value) in &self.params {
            let v: serde_yaml::Value = serde_yaml::from_str(value)
                .map_err(|e| NodeError::param(name, value, format!("not a YAML value: {e}")))?;
            p = set(p, name, yaml_json(v)?, &format!("-p {name}:={value}"))?;
        }
        if let Some(ns) = &self.namespace {
            p.namespace = ns.clone();
        }
        if let Some(n) = &self.node_name {
            p.node_name = n.clone();
        }
        resolve_topics(&mut p, &self.remaps)?;
        Ok(p)
    }
}

/// A YAML value as JSON (the form `Params` is set through).
fn yaml_json(v: serde_yaml::Value) -> Result<Value, NodeError> {
    serde_json::to_value(v).map_err(|e| NodeError::param("--ros-args", "a YAML value", e.to_string()))
}

/// `p` with the parameter `name` (dotted for nested tables) set to `value`; an unknown name or a
/// value of the wrong type is refused naming `source`.
fn set(p: Params, name: &str, value: Value, source: &str) -> Result<Params, NodeError> {
    let mut tree = serde_json::to_value(&p).expect("parameters serialise");
    let mut at = &mut tree;
    let mut parts = name.split('.').peekable();
    while let Some(part) = parts.next() {
        let Value::Object(map) = at else {
            return Err(NodeError::param(
                name,
                source,
                "not a parameter of dyad-node (see dyad-node.toml)",
            ));
        };
        if !map.contains_key(part) {
            return Err(NodeError::param(
                name,
                source,
                "not a parameter of dyad-node (see dyad-node.toml)",
            ));
        }
        if parts.peek().is_none() {
            map.insert(part.to_string(), value);
            break;
        }
        at = map.get_mut(part).expect("checked above");
    }
    serde_json::from_value(tree).map_err(|e| NodeError::param(name, source, e.to_string()))
}

/// Every `(dotted name, value)` under a `ros__parameters` map, nested maps flattened as ROS 2
/// does.
fn flatten(prefix: &str, v: Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Object(map) => {
            for (k, v) in map {
                let name = if prefix.is_empty() {
                    k
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, v, out);
            }
        }
        leaf => out.push((prefix.to_string(), leaf)),
    }
}

/// `p` with the parameters of a ROS 2 parameter file for this node: the `/**` entry, then the
/// node's own (`<node>`, `/<node>` or `/<ns>/<node>`).
fn params_file(path: &Path, p: Params, node: Option<&str>, ns: Option<&str>) -> Result<Params, NodeError> {
    let text = std::fs::read_to_string(path).map_err(NodeError::io(path))?;
    let file_err = |message: String| NodeError::ParamFile {
        path: path.into(),
        message,
    };
    let doc: serde_yaml::Value = serde_yaml::from_str(&text).map_err(|e| file_err(e.to_string()))?;
    let Value::Object(entries) = yaml_json(doc)? else {
        return Err(file_err(
            "want a map of node names (`/**:` or `node_name:`) to `ros__parameters:`".into(),
        ));
    };
    let node = node.unwrap_or(&p.node_name).to_string();
    let ns = ns.unwrap_or(&p.namespace).trim_end_matches('/').to_string();
    let mut ours = vec!["/**".to_string(), node.clone(), format!("/{node}")];
    // In the root namespace `/<ns>/<node>` is `/<node>` again: each entry is applied once.
    let qualified = format!("{ns}/{node}");
    if !ours.contains(&qualified) {
        ours.push(qualified);
    }
    let mut p = p;
    for key in &ours {
        let Some(entry) = entries.get(key) else { continue };
        let Some(params) = entry.get("ros__parameters") else {
            return Err(file_err(format!("`{key}:` has no `ros__parameters:` map")));
        };
        let mut flat = Vec::new();
        flatten("", params.clone(), &mut flat);
        for (name, value) in flat {
            p = set(p, &name, value, &format!("{} ({key})", path.display()))?;
        }
    }
    Ok(p)
}

/// A topic name resolved against the node's namespace: an absolute name stays, a relative one
/// joins the namespace, `~/x` joins the node's own name.
fn resolve(name: &str, namespace: &str, node: &str) -> String {
    let ns = namespace.trim_end_matches('/');
    if name.starts_with('/') {
        name.to_string()
    } else if let Some(rest) = name.strip_prefix("~/") {
        format!("{ns}/{node}/{rest}")
    } else {
        format!("{ns}/{name}")
    }
}

/// Resolves and remaps every topic parameter of `p`.
fn resolve_topics(p: &mut Params, remaps: &[(String, String)]) -> Result<(), NodeError> {
    if !p.namespace.starts_with('/') {
        return Err(NodeError::param(
            "namespace",
            &p.namespace,
            "use an absolute namespace such as /lab",
        ));
    }
    let (ns, node) = (p.namespace.clone(), p.node_name.clone());
    let remaps: Vec<(String, String)> = remaps
        .iter()
        .map(|(from, to)| (resolve(from, &ns, &node), resolve(to, &ns, &node)))
        .collect();
    for topic in p.topics_mut() {
        let resolved = resolve(topic, &ns, &node);
        *topic = remaps
            .iter()
            .find(|(from, _)| *from == resolved)
            .map_or(resolved, |(_, to)| to.clone());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_string).collect()
    }

    fn applied(args: &str) -> Result<Params, NodeError> {
        RosArgs::parse(&words(args))?.apply(Params::default())
    }

    #[test]
    fn remaps_namespace_and_node_name_resolve_as_in_ros_2() {
        let p = applied(
            "-r __ns:=/lab -r __node:=st -r /X2_SRA_A/joint_states:=/exo_a/joint_states \
             -p output_topic:=predicted -r predicted:=/controller/predicted -p status_topic:=~/status",
        )
        .unwrap();
        assert_eq!((p.namespace.as_str(), p.node_name.as_str()), ("/lab", "st"));
        assert_eq!(p.input_topic, "/exo_a/joint_states", "an absolute remap");
        assert_eq!(
            p.output_topic, "/controller/predicted",
            "a relative name remapped in the namespace"
        );
        assert_eq!(p.status_topic, "/lab/st/status", "~ is the node's own name");
        assert_eq!(
            p.torque_topic, "/synthetic_therapist/interaction_torque",
            "absolute names stay"
        );
        let p = applied("-r __ns:=/lab -p output_topic:=out").unwrap();
        assert_eq!(p.output_topic, "/lab/out");
    }

    #[test]
    fn parameters_are_typed_yaml_and_named_like_the_toml_keys() {
        let p =
            applied("-p future_distance:=4 -p limits.max_step_rad:=0.01 -p best_effort_input:=true").unwrap();
        assert_eq!(
            (p.future_distance, p.limits.max_step_rad, p.best_effort_input),
            (4, 0.01, true)
        );
        for (args, names) in [
            ("-p nope:=1", "nope"),
            ("-p future_distance:=four", "future_distance"),
            ("-p limits.nope:=1", "limits.nope"),
            ("--log-level debug", "--log-level"),
            ("-r a", "write NAME:=VALUE"),
            ("-r st:a:=b", "node-specific"),
            ("-p", "give it a value"),
        ] {
            let err = applied(args).unwrap_err().to_string();
            assert!(err.contains(names), "{args}: {err}");
        }
    }

    #[test]
    fn a_ros_2_parameter_file_sets_what_is_for_this_node() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("params.yaml");
        std::fs::write(
            &file,
            "/**:\n  ros__parameters:\n    future_distance: 3\n    limits:\n      max_step_rad: 0.02\n\
             st:\n  ros__parameters:\n    stale_timeout_ms: 40.0\n\
             other_node:\n  ros__parameters:\n    future_distance: 9\n",
        )
        .unwrap();
        let f = file.to_str().unwrap();
        let p = applied(&format!("-r __node:=st --params-file {f} -p future_distance:=5")).unwrap();
        assert_eq!((p.limits.max_step_rad, p.stale_timeout_ms), (0.02, 40.0));
        assert_eq!(p.future_distance, 5, "-p comes after the file");
        let p = applied(&format!("--params-file {f}")).unwrap();
        assert_eq!(
            (p.future_distance, p.stale_timeout_ms),
            (3, 20.0),
            "only /** is for synthetic_therapist"
        );
        std::fs::write(&file, "/**:\n  ros__parameters:\n    limits: {nope: 1}\n").unwrap();
        let err = applied(&format!("--params-file {f}")).unwrap_err().to_string();
        assert!(
            err.contains("limits.nope") && err.contains("params.yaml"),
            "{err}"
        );
        std::fs::write(&file, "/**:\n  future_distance: 3\n").unwrap();
        let err = applied(&format!("--params-file {f}")).unwrap_err().to_string();
        assert!(err.contains("ros__parameters"), "{err}");
    }
}
