//! The node's settings as ROS 2 parameters: every key of the TOML configuration it runs
//! with (the planners' settings and the LiDAR the planner was trained for) and the node's
//! own (topics, frames, rates), declared on the node so that `ros2 param list` and
//! `ros2 param get` show what it runs with.
//!
//! The parameters are read-only once the node runs: a planner is built from its settings at
//! start, so a `ros2 param set` is refused with the reason (set them at start with
//! `--set KEY=VALUE` or a `--config` file instead).

use ros2_client::ParameterValue;

/// Every leaf of the TOML document `text` under the tables `sections` (all when empty), as
/// `section.key.subkey` → value. Arrays of one kind become the matching array parameter;
/// mixed arrays and tables inside arrays become their TOML text.
pub fn from_toml(
    text: &str,
    sections: &[&str],
) -> Result<Vec<(String, ParameterValue)>, lflh_ros::RosError> {
    let table: toml::Table = text
        .parse()
        .map_err(|e| lflh_ros::RosError::Message(format!("configuration: {e}")))?;
    let mut out = Vec::new();
    for (k, v) in &table {
        if sections.is_empty() || sections.contains(&k.as_str()) {
            flatten(k, v, &mut out);
        }
    }
    Ok(out)
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, ParameterValue)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten(&format!("{prefix}.{k}"), v, out);
            }
        }
        other => out.push((prefix.to_string(), value(other))),
    }
}

fn value(v: &toml::Value) -> ParameterValue {
    use toml::Value as V;
    match v {
        V::String(s) => ParameterValue::String(s.clone()),
        V::Integer(i) => ParameterValue::Integer(*i),
        V::Float(f) => ParameterValue::Double(*f),
        V::Boolean(b) => ParameterValue::Boolean(*b),
        V::Datetime(d) => ParameterValue::String(d.to_string()),
        V::Array(a) => {
            if a.iter().all(|x| x.is_float() || x.is_integer()) && a.iter().any(|x| x.is_float()) {
                ParameterValue::DoubleArray(
                    a.iter()
                        .map(|x| {
                            x.as_float()
                                .unwrap_or_else(|| x.as_integer().unwrap_or(0) as f64)
                        })
                        .collect(),
                )
            } else if a.iter().all(|x| x.is_integer()) && !a.is_empty() {
                ParameterValue::IntegerArray(a.iter().filter_map(|x| x.as_integer()).collect())
            } else if a.iter().all(|x| x.is_bool()) && !a.is_empty() {
                ParameterValue::BooleanArray(a.iter().filter_map(|x| x.as_bool()).collect())
            } else if a.iter().all(|x| x.is_str()) && !a.is_empty() {
                ParameterValue::StringArray(
                    a.iter()
                        .filter_map(|x| x.as_str().map(String::from))
                        .collect(),
                )
            } else {
                ParameterValue::String(v.to_string())
            }
        }
        V::Table(_) => ParameterValue::String(v.to_string()),
    }
}

/// Why a parameter cannot be changed while the node runs (the validator's answer to every
/// `set`, except of `use_sim_time` to its current value).
pub fn read_only(name: &str) -> String {
    format!(
        "parameter `{name}` is read-only while the node runs: the planner is built from it at start; restart the node with `--set {name}=VALUE` (or a --config file)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_leaf_becomes_one_parameter_of_its_type() {
        let text = r#"
            [planners.dwa]
            max_vel = 0.5
            samples = 20
            names = ["a", "b"]
            weights = [1, 2.5]
            [planners.learned]
            recovery = true
            [sim.lidar]
            beams = 720
            [other]
            x = 1
        "#;
        let p = from_toml(text, &["planners", "sim"]).unwrap();
        let get = |k: &str| p.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone());
        assert_eq!(
            get("planners.dwa.max_vel"),
            Some(ParameterValue::Double(0.5))
        );
        assert_eq!(
            get("planners.dwa.samples"),
            Some(ParameterValue::Integer(20))
        );
        assert_eq!(
            get("planners.dwa.names"),
            Some(ParameterValue::StringArray(vec!["a".into(), "b".into()]))
        );
        assert_eq!(
            get("planners.dwa.weights"),
            Some(ParameterValue::DoubleArray(vec![1.0, 2.5]))
        );
        assert_eq!(
            get("planners.learned.recovery"),
            Some(ParameterValue::Boolean(true))
        );
        assert_eq!(get("sim.lidar.beams"), Some(ParameterValue::Integer(720)));
        assert_eq!(get("other.x"), None);
        assert_eq!(p.len(), 6);
        assert!(from_toml("not = = toml", &[]).is_err());
    }
}
