//! The rules that tie nodes' settings to the graph's one clock (`[graph] clock`), applied by
//! `parta launch` (and `--check`) and by the in-process evaluation, so both run a graph the
//! same way.
//!
//! In lockstep the sim steps `steps_per_setpoint` physics steps per setpoint and the
//! trajectory runs one cycle per step, so the trajectory's `control_rate_hz` follows from the
//! sim's settings: it is derived when the launch file leaves it out and refused when it says
//! something else. In realtime the two rates are independent (the trajectory runs at its own
//! 1 kHz and the sim at its physics rate).

use parta_runtime::launch::LaunchFile;
use parta_schemas::GraphClock;
use parta_sim::SimSettings;

/// Relative difference two rates may have and still be the same rate.
const RATE_TOLERANCE: f64 = 0.01;

/// The trajectory rate a lockstep sim with these settings needs: one cycle per setpoint.
pub fn lockstep_rate_hz(sim: &SimSettings) -> f64 {
    sim.physics_hz / f64::from(sim.steps_per_setpoint.max(1))
}

/// The trajectory's `control_rate_hz` in a graph on `clock` with this sim: `given` when it
/// agrees, the derived rate when it is absent (lockstep), or why it contradicts the sim.
pub fn trajectory_rate(
    clock: GraphClock,
    sim: &SimSettings,
    given: Option<f64>,
) -> Result<Option<f64>, String> {
    if clock != GraphClock::Lockstep {
        return Ok(given);
    }
    let derived = lockstep_rate_hz(sim);
    match given {
        None => Ok(Some(derived)),
        Some(rate) if ((rate - derived) / derived).abs() <= RATE_TOLERANCE => Ok(Some(rate)),
        Some(rate) => Err(format!(
            "settings.control_rate_hz = {rate} contradicts the lockstep sim, which steps \
             physics_hz / steps_per_setpoint = {derived} times per second of driver time \
             (leave control_rate_hz out: it is derived)"
        )),
    }
}

fn program(node: &parta_runtime::launch::NodeSpec) -> String {
    node.executable
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Applies [`trajectory_rate`] to a launch file: fills in the trajectory's derived rate, or
/// returns `node "NAME": REASON` for a trajectory whose rate contradicts the sim. A graph
/// without a `parta-sim` (a hardware driver) or whose settings do not parse is left to the
/// nodes' own checks.
pub fn apply(graph: &mut LaunchFile) -> Result<(), String> {
    let Some(sim) = graph.nodes.iter().find(|n| program(n) == "parta-sim") else {
        return Ok(());
    };
    let Ok(sim): Result<SimSettings, _> = sim.settings.clone().try_into() else {
        return Ok(());
    };
    let clock = graph.clock;
    for node in graph
        .nodes
        .iter_mut()
        .filter(|n| program(n) == "parta-trajectory")
    {
        let given = match node.settings.get("control_rate_hz") {
            None => None,
            Some(v) => match v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) {
                Some(rate) => Some(rate),
                None => continue,
            },
        };
        match trajectory_rate(clock, &sim, given) {
            Ok(Some(rate)) => {
                node.settings
                    .insert("control_rate_hz".into(), toml::Value::Float(rate));
            }
            Ok(None) => {}
            Err(reason) => return Err(format!("node {:?}: {reason}", node.name)),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim(physics_hz: f64, steps_per_setpoint: u32) -> SimSettings {
        SimSettings {
            physics_hz,
            steps_per_setpoint,
            ..SimSettings::default()
        }
    }

    #[test]
    fn lockstep_derives_the_rate_and_refuses_a_contradiction() {
        let s = sim(240.0, 2);
        assert_eq!(lockstep_rate_hz(&s), 120.0);
        let lockstep = GraphClock::Lockstep;
        assert_eq!(trajectory_rate(lockstep, &s, None), Ok(Some(120.0)));
        assert_eq!(trajectory_rate(lockstep, &s, Some(120.5)), Ok(Some(120.5)));
        let e = trajectory_rate(lockstep, &s, Some(1000.0)).unwrap_err();
        assert!(
            e.contains("control_rate_hz = 1000") && e.contains("= 120"),
            "{e}"
        );
        assert!(
            trajectory_rate(lockstep, &s, Some(122.0)).is_err(),
            "beyond 1 %"
        );
    }

    #[test]
    fn realtime_leaves_the_rate_to_the_trajectory() {
        let s = sim(240.0, 1);
        let realtime = GraphClock::Realtime;
        assert_eq!(trajectory_rate(realtime, &s, None), Ok(None));
        assert_eq!(trajectory_rate(realtime, &s, Some(500.0)), Ok(Some(500.0)));
    }

    fn graph(clock: &str, trajectory_settings: &str) -> Result<LaunchFile, String> {
        let text = format!(
            "[graph]\nname = \"g\"\nclock = \"{clock}\"\n\
             [[node]]\nname = \"sim\"\nexecutable = \"/bin/true\"\n\
             [node.settings]\nphysics_hz = 300\nsteps_per_setpoint = 3\n\
             [[node]]\nname = \"traj\"\nexecutable = \"/bin/true\"\n\
             [node.settings]\n{trajectory_settings}\n"
        );
        let mut graph =
            LaunchFile::parse(&text, std::path::Path::new("/g.toml")).map_err(|e| e.to_string())?;
        // Named by program, whatever the path: stand-ins for the real binaries.
        graph.nodes[0].executable = "/opt/parta-sim".into();
        graph.nodes[1].executable = "/opt/parta-trajectory".into();
        apply(&mut graph).map(|()| graph)
    }

    #[test]
    fn a_launch_file_gets_the_derived_rate_or_names_the_node_that_contradicts_it() {
        let g = graph("lockstep", "").unwrap();
        let traj = g.nodes.iter().find(|n| n.name == "traj").unwrap();
        assert_eq!(traj.settings["control_rate_hz"].as_float(), Some(100.0));
        let e = graph("lockstep", "control_rate_hz = 1000").unwrap_err();
        assert!(
            e.starts_with("node \"traj\": settings.control_rate_hz"),
            "{e}"
        );
        let g = graph("realtime", "").unwrap();
        let traj = g.nodes.iter().find(|n| n.name == "traj").unwrap();
        assert!(!traj.settings.contains_key("control_rate_hz"));
    }
}
