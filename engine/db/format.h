// The on-disk layout of a mocapdb file: format version and table names.
// docs/FORMAT.md describes every table; schema/mocapdb.fbs every record.
#pragma once

#include <cstdint>
#include <string_view>

namespace mocapdb::db {

// Bumped when a build can no longer read older files (or older builds the new
// ones). 1: the original layout, written to every new file. 2: a model record
// may carry a discriminant part (ModelRecord lda_*), which a format-1 build
// would silently drop (its embeddings would then disagree with the stored
// ones): a build writes 2 only when it stores such a model, so other files
// stay readable by format-1 builds. 3: every record is sealed (a CRC-32C
// over key and record, storage/seal.h) and a value without a seal is
// Corruption; what format 2 allows is allowed too. Files of format 1 and 2
// keep their format and are written as older builds write them (no seals;
// a seal found is checked) until `upgrade` seals them and marks them 3.
// 4: a model record may apply speed normalisation (ModelRecord
// speed_normalize), which builds reading up to 3 would silently skip
// (their query and insert embeddings would then disagree with the stored
// ones); written by a build that stores such a model, sealed like 3 (a file
// of format 1 or 2 must be upgraded first: build refuses). This build reads
// 5: the database's DTW may carry an ERP term (ParamsRecord / IndexRecord
// erp_weight, erp_scale), which builds reading up to 4 would skip (their
// distances would then disagree with the index's tables); written like 4,
// by a build that stores such params. 6: a model record may smooth the
// yaw rate (ModelRecord yaw_smoothing_seconds), which builds reading up to 5
// would skip (embeddings disagreeing, as for 4); written like 4, by a build
// that stores such a model. This build reads 1 to 6 and creates 3.
inline constexpr std::uint32_t kFormatVersion = 6;       // the newest this build reads
inline constexpr std::uint32_t kFormatOldest = 1;        // the oldest it reads
inline constexpr std::uint32_t kFormatCreate = 3;        // written to a new file
inline constexpr std::uint32_t kFormatDiscriminant = 2;  // the least a file with a discriminant model has
inline constexpr std::uint32_t kFormatSealed = 3;        // from here every record is sealed
inline constexpr std::uint32_t kFormatSpeedNormalized = 4;  // the least a file with a speed-normalised model has
inline constexpr std::uint32_t kFormatErpTerm = 5;  // the least a file whose DTW has an ERP term has
inline constexpr std::uint32_t kFormatYawSmoothed = 6;  // the least a file with a yaw-smoothing model has

namespace table {
inline constexpr std::string_view kMeta = "meta";            // "format", "state", "params"
inline constexpr std::string_view kClips = "clips";          // u64 id -> ClipRecord
inline constexpr std::string_view kChecksums = "checksums";  // u64 checksum -> u64 id
inline constexpr std::string_view kMotion = "motion";        // u64 id -> MotionRecord
inline constexpr std::string_view kFeatures = "features";    // u64 id -> FeatureRecord
inline constexpr std::string_view kEmbeddings = "embeddings";// u64 id -> EmbeddingRecord
inline constexpr std::string_view kModels = "models";        // u32 version -> ModelRecord
inline constexpr std::string_view kIndex = "index";          // "current" -> IndexRecord
inline constexpr std::string_view kRefDist = "refdist";      // u64 id -> RefRowRecord
inline constexpr std::string_view kFar = "far";              // u32 ref -> u64 ids (DUPSORT, DUPFIXED)
inline constexpr std::string_view kNear = "near";            // u32 ref -> u64 ids (DUPSORT, DUPFIXED)
inline constexpr std::string_view kRefSeq = "refseq";        // u32 ref -> RefSeqRecord
inline constexpr std::string_view kTags = "tags";            // "key=value" -> u64 ids (DUPSORT, DUPFIXED)
}  // namespace table

inline constexpr std::string_view kMetaFormat = "format";
inline constexpr std::string_view kMetaState = "state";
inline constexpr std::string_view kMetaParams = "params";
inline constexpr std::string_view kIndexCurrent = "current";

// Bounds applied when decoding stored records (a damaged length never drives
// a huge allocation).
inline constexpr std::uint64_t kMaxStoredValues = 1ull << 31;   // doubles in one motion
inline constexpr std::uint64_t kMaxStoredFloats = 1ull << 31;

}  // namespace mocapdb::db
