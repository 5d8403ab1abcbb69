#include "engine/distance/sequence_set.h"

#include <algorithm>
#include <cassert>
#include <string>
#include <utility>

namespace mocapdb::distance {

SequenceSet::SequenceSet(uint32_t dims) : dims_(dims) {}

SequenceSet::SequenceSet(const SequenceSet& other)
    : dims_(other.dims_),
      blocks_(other.blocks_),
      where_(other.where_),
      frames_(other.frames_),
      radii_(other.radii_),
      ids_(other.ids_),
      summaries_(other.summaries_) {}

SequenceSet& SequenceSet::operator=(const SequenceSet& other) {
  if (this != &other) *this = SequenceSet(other);
  return *this;
}

// A block another set references (through a copy or add_shared) is never
// written again: growing it could move the frames under that set's views.
// own_ and this set's blocks_ entry hold two references; more means shared.
void SequenceSet::start_own_block_if_shared() {
  if (own_ && own_.use_count() <= 2) return;
  own_ = std::make_shared<Block>();
  own_index_ = static_cast<uint32_t>(blocks_.size());
  blocks_.push_back(own_);
}

void SequenceSet::make_room(size_t floats) {
  if (own_->capacity() - own_->size() >= floats) return;
  if (own_->empty()) {
    own_->reserve(std::max(floats, kFirstBlockFloats));
    return;
  }
  const size_t next = std::max(floats, std::min(kMaxBlockFloats, 2 * own_->capacity()));
  own_ = std::make_shared<Block>();
  own_index_ = static_cast<uint32_t>(blocks_.size());
  blocks_.push_back(own_);
  own_->reserve(next);
}

void SequenceSet::reserve(size_t sequences, size_t total_frames) {
  if (total_frames > 0) {
    start_own_block_if_shared();
    make_room(3 * total_frames * dims_);  // frames + envelope
  }
  where_.reserve(sequences);
  frames_.reserve(sequences);
  radii_.reserve(sequences);
  ids_.reserve(sequences);
  summaries_.reserve(sequences);
}

Status SequenceSet::checked_add(uint64_t id, SeqView seq, SeqSummary summary) {
  const std::string where = "sequence " + std::to_string(id);
  MOCAPDB_RETURN_IF_ERROR(check_sequence(seq).WithContext(where));
  if (seq.dims != dims_) {
    return Status::InvalidArgument(where + ": has " + std::to_string(seq.dims) +
                                   " dims, the set holds " + std::to_string(dims_));
  }
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  if (summary.upper.size() != count || summary.lower.size() != count ||
      summary.frame_sum.size() != dims_ || summary.envelope_radius == 0) {
    return Status::InvalidArgument(where + ": summary does not match the sequence (envelope " +
                                   std::to_string(summary.upper.size()) + "/" +
                                   std::to_string(summary.lower.size()) + " floats, expected " +
                                   std::to_string(count) + ")");
  }
  start_own_block_if_shared();
  make_room(3 * count);
  where_.push_back({own_index_, own_->size()});
  own_->insert(own_->end(), seq.data, seq.data + count);
  own_->insert(own_->end(), summary.upper.begin(), summary.upper.end());
  own_->insert(own_->end(), summary.lower.begin(), summary.lower.end());
  frames_.push_back(seq.frames);
  radii_.push_back(summary.envelope_radius);
  ids_.push_back(id);
  summary.upper = {};  // held in the block
  summary.lower = {};
  summaries_.push_back(std::make_shared<const SeqSummary>(std::move(summary)));
  return Status::OK();
}

SeqSummary SequenceSet::full_summary(size_t i) const {
  SeqSummary s = summary(i);
  const size_t count = static_cast<size_t>(frames_[i]) * dims_;
  s.upper.assign(upper(i), upper(i) + count);
  s.lower.assign(lower(i), lower(i) + count);
  return s;
}

void SequenceSet::add_shared(const SequenceSet& from, size_t i) {
  assert(from.dims_ == dims_ && i < from.size());
  if (remap_from_ != &from || remap_.size() != from.blocks_.size()) {
    remap_from_ = &from;
    remap_.assign(from.blocks_.size(), UINT32_MAX);
  }
  const uint32_t b = from.where_[i].block;
  // The cache is keyed by the source's address, which a later set may reuse:
  // an entry counts only if it still names the source's block.
  if (remap_[b] >= blocks_.size() || blocks_[remap_[b]] != from.blocks_[b]) {
    uint32_t at = 0;
    while (at < blocks_.size() && blocks_[at] != from.blocks_[b]) ++at;
    if (at == blocks_.size()) blocks_.push_back(from.blocks_[b]);
    remap_[b] = at;
  }
  where_.push_back({remap_[b], from.where_[i].offset});
  frames_.push_back(from.frames_[i]);
  radii_.push_back(from.radii_[i]);
  ids_.push_back(from.ids_[i]);
  summaries_.push_back(from.summaries_[i]);
}

void SequenceSet::add(uint64_t id, SeqView seq, SeqSummary summary) {
  [[maybe_unused]] const Status s = checked_add(id, seq, std::move(summary));
  assert(s.ok() && "SequenceSet::add: invalid sequence (use checked_add)");
}

}  // namespace mocapdb::distance
