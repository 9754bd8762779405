//! `site-server migrate --from sqlite:PATH --to postgres:URL --site ID`: copies a site's
//! whole history (frames with their observations, site-track updates in order, alerts
//! and what was done to them, safety changes, transforms, merges, zones and mutes, the
//! plan and its image, tokens, reserved site-track ids) from a SQLite store into an
//! empty site of another store.

use crate::store::{SqliteStore, Store, StoreError};

/// What a migration copied.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Migrated {
    /// Records written (frames, site-track batches, alerts, ...).
    pub records: u64,
    /// Rows the target stored for them.
    pub rows: u64,
    /// Tokens, zones, mutes, alert actions, plan and image.
    pub other: u64,
}

/// Why a migration cannot start.
#[derive(Debug, thiserror::Error)]
pub enum MigrateError {
    /// The target site already holds history: a second copy would double it.
    #[error("the target site already holds history (frames or site tracks): migrate into an empty site")]
    TargetNotEmpty,
    /// A store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Copies everything of `from` into `to` in batches of about `page` rows.
pub fn migrate(from: &SqliteStore, to: &dyn Store, page: usize) -> Result<Migrated, MigrateError> {
    let target = to.resume_state()?;
    if !target.robots.is_empty() || target.max_site_track_id > 0 {
        return Err(MigrateError::TargetNotEmpty);
    }
    let mut m = Migrated::default();
    let extras = from.export(page, &mut |records| {
        m.records += records.len() as u64;
        m.rows += to.append(&records)?;
        Ok(())
    })?;
    for (id, action) in &extras.alert_actions {
        m.other += u64::from(to.put_alert_action(id, action)?);
    }
    for z in &extras.zones {
        to.put_zone(z)?;
        m.other += 1;
    }
    for mute in &extras.mutes {
        to.put_mute(mute)?;
        m.other += 1;
    }
    let known: std::collections::HashSet<String> = to.tokens()?.into_iter().map(|t| t.id).collect();
    for t in extras.tokens.iter().filter(|t| !known.contains(&t.id)) {
        to.put_token(t)?;
        m.other += 1;
    }
    if let Some(p) = &extras.plan {
        to.put_plan(p)?;
        m.other += 1;
    }
    if let Some((image, data)) = &extras.plan_image {
        to.put_plan_image(image, data)?;
        m.other += 1;
    }
    let resume = from.resume_state()?;
    to.reserve_site_track_ids(extras.reserved_ids.max(resume.max_site_track_id))?;
    Ok(m)
}
