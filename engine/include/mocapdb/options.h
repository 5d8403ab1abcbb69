// Options for opening, importing, building and querying. Every field states
// its default, unit and whether it can change after the database is created.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb {

struct Options {
  // Create the file when it does not exist. Default true.
  bool create_if_missing = true;
  // Open with MDB_RDONLY: queries only; writes return FailedPrecondition.
  bool read_only = false;
  // Initial LMDB map size in bytes; grows automatically (doubling) when full,
  // up to max_map_size (at most 2^46). Cheap: the file is sparse until written.
  std::uint64_t initial_map_size = 256ull << 20;
  std::uint64_t max_map_size = 1ull << 40;
  // Threads for import parsing, embedding, scans and loading the search
  // state (decoding the clip and embedding records). 0 = hardware threads.
  int threads = 0;
  // Skip fsync on commit (tests and bulk loads only: a crash may lose the
  // last transactions, never corrupt older ones). Default false.
  bool no_sync = false;
};

// A tag as clips store it: a key of 1-128 characters [A-Za-z0-9_.-], a value
// without newlines of at most 256 bytes (key=value is an LMDB key, at most
// 511 bytes). InvalidArgument naming the problem otherwise; an empty value
// passes here (WriteBatch::set_tag takes it as "remove the tag").
Status check_tag(std::string_view key, std::string_view value);

// A file-stem pattern (TagRules::name_pattern): literal text and {field}
// placeholders, each field a valid tag key named once, no two placeholders
// side by side. InvalidArgument naming the problem otherwise.
Status check_name_pattern(std::string_view pattern);

// How tags are derived for imported clips (all optional, combined).
struct TagRules {
  std::map<std::string, std::string> fixed;  // --tag key=value on every clip
  // File-stem pattern with {field} placeholders, e.g. the Bandai preset
  // "dataset-{dataset}_{content}_{style}_{id}". A placeholder matches a
  // non-empty run of characters (shortest first) and the whole stem must
  // match; a stem that does not match gets no pattern tags (not an error).
  std::string name_pattern;
  // CSV manifest: header row "file,key1,key2,..."; rows keyed by file stem
  // or file name. Missing file -> NotFound; malformed row -> InvalidArgument.
  std::optional<std::filesystem::path> manifest;
};

struct ImportOptions {
  TagRules tags;
  // ASF to pair with every AMC (default: the longest-prefix rule in its folder).
  std::optional<std::filesystem::path> asf;
  // JSON mapping file canonical joint -> source joint name, for skeletons
  // neither the built-in tables nor the structural fallback map (or map as
  // wanted); it replaces both.
  std::optional<std::filesystem::path> mapping_file;
  // true: any bad file aborts the whole import with the database unchanged.
  // false (default): bad files are skipped and reported, good ones land.
  bool strict = false;
  // Parallel parsing threads (0 = Options::threads).
  int jobs = 0;
  // Files per write transaction when not strict (bounds memory). Default 256.
  std::size_t batch = 256;
  // When not null and set (by any thread) during the import: it stops
  // before the next batch is written and returns Cancelled. The batches
  // written before stay (import's `partial` report names them, and every
  // file of the batch it stopped at, read or not, as not_written; its
  // bytes_parsed counts what was read); a strict import writes nothing.
  // Owned by the caller, read with relaxed loads.
  const std::atomic<bool>* cancel = nullptr;
};

struct ImportProgress {
  std::size_t done = 0, total = 0;
};
using ProgressFn = std::function<void(const ImportProgress&)>;

struct ImportReport {
  struct Failure {
    std::string file;
    std::string error;  // "file:line: problem"
  };
  std::vector<std::uint64_t> inserted;       // new clip ids
  std::vector<std::string> duplicates;       // files already in the database (same checksum)
  std::vector<Failure> failures;
  std::uint64_t bytes_parsed = 0;
  double seconds_parse = 0, seconds_total = 0;
  std::size_t embedded = 0;                  // clips embedded with the stored model
  std::size_t indexed = 0;                   // clips added to the reference index
  // After an error, a cancel or running out of memory stopped a non-strict
  // import: the files not stored because it stopped (the readable files of
  // the batch whose write failed, every file after it). Import them again
  // to finish.
  std::vector<std::string> not_written;
  // With a manifest: given files that no row names (they got no manifest
  // tags), and rows naming none of the given files, as "MANIFEST:LINE: NAME".
  std::vector<std::string> without_manifest_row;
  std::vector<std::string> unused_manifest_rows;
  // Options that had no effect, e.g. an ASF given with no .amc file.
  std::vector<std::string> warnings;
};

// Parameters of `build`: the embedding model and the reference index.
// Stored in the database; changing them needs build --retrain / --reindex
// (a changed distance or DTW band rebuilds the index by itself).
struct BuildOptions {
  bool retrain = false;       // make a new model version even if one exists
  // Re-select references even if an index exists. Without it an existing
  // index is kept, unless it was built under another distance or DTW band
  // than this build's (it is rebuilt then, so the queries keep their index).
  bool reindex = false;
  bool index_only = false;    // keep the model, (re)build only the index
  bool skip_index = false;    // train/embed only
  // Embedding. Defaults chosen on the dev data (docs/DEFAULTS.md): PCA
  // beat Isomap d8..16 by 1.5-2 points of P@1 and P@10 and varied less with
  // the training sample (d12 until Round 12, d16 since: with speed
  // normalisation d12 / d13 lose 2.8 / 2.5 points of P@1 on the forward
  // unseen-style split, d14-d24 none); the three groups weighted alike (velocities 1):
  // clips of styles the database has never seen (Round 7: styles held out,
  // queried by file) are found at P@1 0.958 vs 0.823 with velocities
  // weighted 2, which scored 1 point higher leave-one-out (velocities also
  // carry the style: an active performer moves faster).
  std::string method = "pca";        // "isomap" | "pca" | "raw" (raw = standardised features, no reduction)
  std::size_t sample_frames = 3000;  // training frames (n); all of them when the clips hold fewer
  int neighbors = 10;                // Isomap k
  int dims = 16;                     // d (Round 12: 12 -> 16 with speed normalisation)
  // Feature frame rate (Hz). Clips whose features were made at another rate
  // are re-featurised from their stored motion through the joint map stored
  // at import (ClipInfo::joint_map, also a mapping file's). A clip imported by
  // a build that did not store the map is re-mapped as import maps (tables,
  // then the structural fallback), and refused with FailedPrecondition naming
  // it when another convention than at import results (a mapping file's
  // clip always is).
  double fps = 10.0;
  float position_weight = 1.0f, angle_weight = 1.0f, velocity_weight = 1.0f;
  // Idle trimming (stored in the model; applied to stored and query clips
  // alike): leading / trailing frames whose motion energy is below this
  // fraction of the clip's 90th-percentile energy are not embedded (0.3 s
  // margin kept, never fewer than 8 frames). 0 = off. 0.5 measured +2.4
  // points of precision@1 on Bandai dataset-1 (a plateau 0.4-0.6),
  // dataset-2 unchanged (docs/DEFAULTS.md, Round 3).
  float idle_trim = 0.5f;
  // Speed normalisation (stored in the model; stored and query clips alike):
  // each clip's pose velocities divided by their median norm over its
  // active frames, so one motion at another tempo or energy (a style) keeps
  // its velocity profile; the root's speed and yaw rate are kept. Measured
  // (docs/DEFAULTS.md, Round 12), with dims 16: a database of one style
  // queried with another, P@1 0.731 -> 0.849 (active stored, normal
  // queried) and 0.969 -> 0.966 the other way; leave-one-out 0.942 -> 0.946.
  bool speed_normalize = true;
  // Yaw-rate smoothing (stored in the model; stored and query clips alike):
  // the root's yaw-rate feature is mostly the pelvis swinging with every
  // step, a turn a slow drift under it; it is replaced by the mean of itself
  // and its average over +- this many seconds (0 = off). Measured
  // (docs/DEFAULTS.md, Round 14): a database of one style queried with
  // another, P@1 / P@10 0.908 / 0.904 -> 0.917 / 0.921 (normal queried) and
  // 0.970 / 0.936 -> 0.970 / 0.942 the other way; leave-one-out P@10 0.912
  // -> 0.919, mAP 0.826 -> 0.870. In [0, 60].
  double yaw_smoothing = 1.0;
  // Tag-supervised discriminant part of the embedding (linear discriminant
  // analysis of the standardised frames, classes = the clips' values of
  // these tag keys, comma-separated like eval --tag; "" or "none" = off):
  // each frame gets min(discriminant_dims, classes - 1) more values,
  // weighted discriminant_weight. Used when at least 2 values have 2 or more
  // clips each (else the model is unsupervised; BuildReport says which);
  // clips without the tag are embedded alike but do not train it. Off by
  // default because it helps only when the tagged clips span the variation
  // of future queries (docs/DEFAULTS.md, Round 8): with content tags over
  // many styles, clips of unseen styles P@1 0.967 -> 0.977, P@10 0.938 ->
  // 0.952 (Round 12 defaults); with one style per content stored, queries
  // in another style lost 3.8 points of P@1 (0.997 -> 0.959, Round 8's
  // defaults). Costs dims more values per frame.
  std::string discriminant_tag;
  int discriminant_dims = 8;
  float discriminant_weight = 2.0f;
  double discriminant_regularization = 0.01;  // of the within-class scatter's mean variance
  std::uint64_t seed = 1;
  // Distance stored as the database default: "dtw" | "erp" | "twed" | "euclidean".
  std::string distance = "dtw";
  // DTW Sakoe-Chiba band, fraction of length. 0.1: unseen styles +1.1
  // points of P@1 over 0.2 (Round 7; 0.05-0.15 a plateau for P@10), and
  // about half the cells per DTW; 0.2 scored 0.3 points higher leave-one-out.
  double band = 0.1;
  // DTW only: the database's distance is DTW + erp_weight * s * ERP (banded
  // like the DTW; s = the median DTW over the median ERP of up to 1 000 pairs of
  // stored clips, measured with each new index). 0 = plain DTW. 0.5 (Round
  // 13): unseen styles P@1 0.849 -> 0.908 one way, 0.966 -> 0.970 the other,
  // leave-one-out mAP 0.813 -> 0.826, for about twice the cells per distance.
  double erp_weight = 0.5;
  // Index (double-reference index).
  std::uint32_t references = 32;     // M
  std::uint32_t per_clip_refs = 8;   // m_s
  double omega = -1;                 // < 0: index default (fraction of median distance)
  // For non-metric distances: the slack is calibrated to keep this share of
  // the sampled clips' true neighbours. 0.995 (0.99 until session 17): the
  // calibration's queries are stored clips, and queries of a style none of
  // them has (dataset-2 normal takes against a database of active ones)
  // kept only 0.972 of their exact answers at 0.99, 0.995 at 0.995, for
  // ~4 % more distances per stored-clip query (docs/INDEX.md, session 17).
  double recall_target = 0.995;
  // Hub reduction (k-NN ranked by max(d - w r_c, (1 - w) d), r_c = the mean
  // distance from clip c to its hub_neighbors nearest clips, measured at
  // index build with one index k-NN per clip; clips inserted later get the
  // median; w in [0, 1)). It
  // counters "hubs", clips in dense regions that crowd every answer: on the
  // dev data leave-one-out it lifts the small-class dataset-1 P@10 by ~6
  // points (docs/DEFAULTS.md, Round 5), but queries of a style the database
  // lacks lose 7-10 points of P@1 (Round 7): the radii reward clips in
  // sparse regions, where far queries land. Off by default: hub_neighbors 0
  // measures nothing; set it (10) to measure the radii, and hub_weight is
  // then the queries' default w (QueryParams::hub_weight overrides).
  std::uint32_t hub_neighbors = 0;
  double hub_weight = 0.25;
  // When not null and set (by any thread) during the build: build returns
  // Cancelled, the database unchanged (checked between stages, per clip
  // embedded, per distance of the index build and per hub radius; training
  // and ERP's scale, once started, end first). Owned by the caller.
  const std::atomic<bool>* cancel = nullptr;
};

struct BuildReport {
  std::uint32_t model_version = 0, index_version = 0;
  std::size_t training_frames = 0, clips_embedded = 0, references = 0;
  double seconds_train = 0, seconds_embed = 0, seconds_index = 0;
  double seconds_hubs = 0;            // of seconds_index: measuring the hub radii
  // The model's discriminant part (new or kept): its dims and classes (0 =
  // none) and tag key(s); the labelled clips that trained it (new models only).
  std::uint32_t discriminant_dims = 0, discriminant_classes = 0;
  std::size_t discriminant_clips = 0;
  std::string discriminant_tag;
  double slack = 0;
  double erp_scale = 0;  // the DTW's ERP term's scale (0 = plain DTW or another distance)
  // The index was rebuilt because this build embedded some clip otherwise
  // than the stored embedding (the kept index's distances no longer held).
  bool index_stale = false;
  // The index was rebuilt because a record of the kept one failed to load
  // (Corruption: a damaged page or record, as verify reports it; or its
  // header missing).
  bool index_damaged = false;
  // Snapshots computed: 1, or more when clips were imported or removed (or
  // another build landed) while this one computed, and it started again.
  std::uint32_t attempts = 1;
  std::vector<double> eigenvalues;
};

}  // namespace mocapdb
