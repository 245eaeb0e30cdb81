//! One episode's launch file: the base file with the episode's object, camera seed, summary
//! file, the graph's clock and the `--set` overrides.

use super::*;

/// Applies one `--set NODE.KEY=VALUE` to the launch document; the error names what is wrong.
pub(crate) fn apply_setting(doc: &mut toml::Table, assignment: &str) -> Result<()> {
    let (path, value) = assignment
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {assignment:?}: expected NODE.KEY=VALUE"))?;
    let (node_name, key) = path
        .trim()
        .split_once('.')
        .filter(|(n, k)| !n.is_empty() && !k.is_empty())
        .ok_or_else(|| anyhow!("--set {assignment:?}: expected NODE.KEY before '='"))?;
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {}", value.trim()))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .ok_or_else(|| {
            anyhow!(
                "--set {assignment:?}: {:?} is not a TOML value",
                value.trim()
            )
        })?;
    let node = doc
        .get_mut("node")
        .and_then(toml::Value::as_array_mut)
        .into_iter()
        .flatten()
        .filter_map(toml::Value::as_table_mut)
        .find(|n| n.get("name").and_then(toml::Value::as_str) == Some(node_name))
        .ok_or_else(|| anyhow!("--set {assignment:?}: no node named {node_name:?}"))?;
    // Dotted keys reach into nested tables (`sim.object.category=...`).
    let mut table = node;
    let mut walked = format!("{node_name}.settings");
    let mut parts: Vec<&str> = std::iter::once("settings").chain(key.split('.')).collect();
    let last = parts.pop().expect("at least the key");
    for part in parts {
        table = table
            .entry(part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {assignment:?}: {walked} is not a table"))?;
        walked = format!("{walked}.{part}");
    }
    table.insert(last.trim().to_owned(), value);
    Ok(())
}

/// The nodes of a launch file found by executable, so renamed nodes still match.
pub(super) fn find_node<'a>(
    doc: &'a mut toml::Table,
    executable: &str,
) -> Option<&'a mut toml::Table> {
    doc.get_mut("node")?
        .as_array_mut()?
        .iter_mut()
        .filter_map(toml::Value::as_table_mut)
        .find(|n| {
            n.get("executable")
                .and_then(toml::Value::as_str)
                .and_then(|e| Path::new(e).file_name())
                .is_some_and(|f| f == executable)
        })
}

pub(super) fn settings_of<'a>(
    doc: &'a mut toml::Table,
    executable: &str,
) -> Result<&'a mut toml::Table> {
    let node = find_node(doc, executable)
        .ok_or_else(|| anyhow!("the launch file has no node running {executable}"))?;
    node.entry("settings")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| anyhow!("{executable}: settings is not a table"))
}

pub(super) fn table_in<'a>(table: &'a mut toml::Table, key: &str) -> Result<&'a mut toml::Table> {
    table
        .entry(key)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| anyhow!("{key} is not a table"))
}

/// What an episode's launch file changes besides the object.
pub(super) struct LaunchChanges {
    pub(super) split: &'static str,
    pub(super) clock: Option<ClockArg>,
    pub(super) oracle: bool,
}

/// One episode's inputs.
pub(super) struct Plan {
    pub(super) category: CategoryArg,
    /// A URDF in place of the generated object of `category` (the launch file's other object
    /// settings kept).
    pub(super) urdf: Option<PathBuf>,
    pub(super) seed: u64,
    pub(super) namespace: String,
    pub(super) launch_file: PathBuf,
    pub(super) summary_file: PathBuf,
    pub(super) log_file: PathBuf,
}

/// The launch file of one episode: the base with this episode's object, camera seed, summary
/// file and overrides.
pub(super) fn episode_launch(
    base: &toml::Table,
    base_dir: &Path,
    launch: &LaunchChanges,
    plan: &Plan,
) -> Result<String> {
    let mut doc = base.clone();
    // The copy lives elsewhere: executables given as paths stay relative to the original.
    if let Some(nodes) = doc.get_mut("node").and_then(toml::Value::as_array_mut) {
        for node in nodes.iter_mut().filter_map(toml::Value::as_table_mut) {
            if let Some(exe) = node.get("executable").and_then(toml::Value::as_str)
                && exe.contains('/')
            {
                let absolute = base_dir.join(exe).display().to_string();
                node.insert("executable".into(), absolute.into());
            }
        }
    }
    {
        let sim = settings_of(&mut doc, "parta-sim")?;
        sim.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
        let object = table_in(sim, "object")?;
        object.remove("spec_file");
        object.remove("urdf_file");
        match &plan.urdf {
            Some(file) => {
                object.insert("urdf_file".into(), file.display().to_string().into());
            }
            None => {
                object.insert("category".into(), plan.category.name().into());
                object.insert("split".into(), launch.split.into());
                object.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
            }
        }
    }
    if let Some(clock) = launch.clock {
        // One clock for the graph; every node gets it from the launcher. The trajectory's rate
        // follows from it (`graph_rules`): derived in lockstep, 1 kHz in realtime.
        let clock = match clock {
            ClockArg::Lockstep => GraphClock::Lockstep,
            ClockArg::Realtime => GraphClock::Realtime,
        };
        table_in(&mut doc, "graph")?.insert(CLOCK_KEY.into(), clock.as_str().into());
        settings_of(&mut doc, "parta-trajectory")?.remove("control_rate_hz");
    }
    if launch.oracle {
        settings_of(&mut doc, "parta-segmenter")?.insert("oracle".into(), true.into());
    }
    let policy = settings_of(&mut doc, "parta-policy")?;
    policy.insert(
        "summary_file".into(),
        plan.summary_file.display().to_string().into(),
    );
    // The random candidate order draws from it; as `parta eval --method` seeds it.
    policy.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
    Ok(toml::to_string(&doc)?)
}
