//! Looking up a campaign's simulator profile (`[problem.sim] profile = ID`) in the store.
//!
//! A campaign config names a stored profile by its id; before the campaign is created,
//! matched or resumed, the id is replaced in the config text by the profile's parameters
//! (a `[problem.sim.profile]` table). The stored campaign then carries the exact numbers
//! it was simulated with, every worker receives them in the job's options (it has no
//! store), and the simulator version, which hashes the options, differs by profile. A
//! config without a profile id is returned unchanged, byte for byte.

use store::Store;
use wing::sim::{ProfileChoice, SIM_VERSION, SimProfile};

use crate::error::{Error, Result};

/// `config_toml` with a stored profile id replaced by the profile's parameters.
pub async fn resolve_profile(store: &Store, config_toml: &str) -> Result<String> {
    let Some(id) = stored_profile_id(config_toml)? else {
        return Ok(config_toml.to_string());
    };
    let row = store.get_profile(id).await.map_err(|e| match e {
        store::Error::NotFound { .. } => Error::invalid(
            "problem.sim.profile",
            format!("no simulator profile {id} in the store; `flapfarm calibrate` stores one"),
        ),
        other => other.into(),
    })?;
    with_profile_table(config_toml, &simulator_profile(&row)?)
}

/// The simulator profile of a stored row, refused when it was fitted with another
/// physics version or holds a factor out of range. Also what `flapfarm sim --profile`
/// uses.
pub fn simulator_profile(row: &store::ProfileRow) -> Result<SimProfile> {
    check_simulator(row.id, &row.profile.base_sim_version)?;
    let id = u64::try_from(row.id)
        .map_err(|_| Error::invalid("problem.sim.profile", format!("bad id {}", row.id)))?;
    let profile = SimProfile::from_values(id, row.profile.values);
    profile
        .validate()
        .map_err(|e| Error::invalid("problem.sim.profile", e.to_string()))?;
    Ok(profile)
}

/// The profile id a config names, if it names one by id.
fn stored_profile_id(config_toml: &str) -> Result<Option<i64>> {
    let Ok(doc) = config_toml.parse::<toml::Table>() else {
        // The campaign config parser reports a malformed config with its location.
        return Ok(None);
    };
    let Some(value) = doc
        .get("problem")
        .and_then(|p| p.get("sim"))
        .and_then(|s| s.get("profile"))
    else {
        return Ok(None);
    };
    match value {
        toml::Value::Integer(id) if *id >= 1 => Ok(Some(*id)),
        toml::Value::Integer(id) => Err(Error::invalid(
            "problem.sim.profile",
            format!("{id} is not a profile id (ids start at 1)"),
        )),
        _ => Ok(None),
    }
}

/// A profile fitted with another physics version would move results in ways nobody
/// measured: refused, with what to do.
fn check_simulator(id: i64, base_sim_version: &str) -> Result<()> {
    let physics = base_sim_version.split('+').next().unwrap_or_default();
    if physics == SIM_VERSION {
        Ok(())
    } else {
        Err(Error::invalid(
            "problem.sim.profile",
            format!(
                "profile {id} was fitted with simulator {physics}, this coordinator runs \
                 {SIM_VERSION}; calibrate again with this version"
            ),
        ))
    }
}

fn with_profile_table(config_toml: &str, profile: &SimProfile) -> Result<String> {
    let mut doc: toml::Table = config_toml
        .parse()
        .map_err(|e| Error::invalid("campaign config", format!("{e}")))?;
    let table = toml::Table::try_from(ProfileChoice::Resolved(*profile))
        .map_err(|e| Error::invalid("problem.sim.profile", e.to_string()))?;
    let sim = doc
        .get_mut("problem")
        .and_then(|p| p.get_mut("sim"))
        .and_then(|s| s.as_table_mut())
        .ok_or_else(|| Error::invalid("problem.sim", "is not a table"))?;
    sim.insert("profile".into(), toml::Value::Table(table));
    toml::to_string(&doc).map_err(|e| Error::invalid("campaign config", e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_integer_profile_is_a_lookup() {
        let plain = "name = \"x\"\n[problem]\ntype = \"wing\"\n";
        assert_eq!(stored_profile_id(plain).expect("ok"), None);
        let with = format!("{plain}[problem.sim]\nprofile = 4\n");
        assert_eq!(stored_profile_id(&with).expect("ok"), Some(4));
        let zero = format!("{plain}[problem.sim]\nprofile = 0\n");
        assert!(stored_profile_id(&zero).is_err());
    }

    #[test]
    fn the_id_becomes_the_parameters_and_parses_back() {
        let text = "name = \"x\"\n[problem]\ntype = \"wing\"\n[problem.sim]\nprofile = 4\n";
        let p = SimProfile::from_values(4, [0.9, 0.8, 1.5]);
        let resolved = with_profile_table(text, &p).expect("resolved");
        let c = eval::CampaignConfig::from_toml(&resolved).expect("parses");
        let eval::ProblemConfig::Wing(w) = c.problem else {
            panic!("wing problem")
        };
        assert_eq!(w.sim.profile, Some(ProfileChoice::Resolved(p)));
    }

    #[test]
    fn another_physics_version_is_refused() {
        assert!(check_simulator(1, &format!("{SIM_VERSION}+00ff")).is_ok());
        let e = check_simulator(1, "wing-sim/0.9.0+00ff").expect_err("old");
        assert!(e.to_string().contains("calibrate again"), "{e}");
    }
}
