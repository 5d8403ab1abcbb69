// bench_embed: Isomap training time and extension throughput (issue 3).
//
//   bench_embed [--source real|synthetic] [--sizes 2000,4000,8000] [--k 10]
//               [--dims 8] [--threads 2] [--queries 20000] [--fps 10]
//               [--seed S] [--out DIR]
//
// For each training size n: samples n frames (embed::sample_frames), trains
// Isomap (time split into kNN graph / geodesics / MDS), extends `queries`
// other frames (frames/s, and the extension of the training rows for the
// exactness error), and the PCA baseline on the same rows. With --out, writes
// the training rows, query rows, our embeddings and the timings so that
// bench/isomap_sklearn.py runs scikit-learn on exactly the same frames and
// reports the speed ratios and the Procrustes residual between the two.
//
// Sources: "real" = every Bandai clip under $MOCAPDB_DATA (or
// /work/shared/data), features at --fps, standardised; "synthetic" = clips
// on a smooth 2-D manifold (gait phase x style) mapped into 144 dimensions
// with harmonics and noise.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "engine/embed/isomap.h"
#include "engine/embed/pca.h"
#include "engine/embed/sampling.h"
#include "engine/features/features.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/joint_mapping.h"

namespace mocapdb::embed {
namespace {

namespace fs = std::filesystem;

struct Config {
  std::string source = "real";
  std::vector<size_t> sizes = {2000, 4000, 8000};
  int k = 10, dims = 8, threads = 2;
  size_t queries = 20000;
  double fps = 10;
  uint64_t seed = 20261213;
  std::string out;
};

struct Corpus {
  size_t dims = 0;
  std::vector<uint32_t> frames_per_clip;
  std::vector<size_t> first_row;  // of each clip in rows
  std::vector<float> rows;        // all frames, standardised
};

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Process CPU time (all threads): on a shared, loaded machine this is the
// stabler measure of work; wall time is printed beside it.
double cpu_now() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

void add_clip(Corpus& c, const float* data, uint32_t frames) {
  c.first_row.push_back(c.rows.size() / c.dims);
  c.frames_per_clip.push_back(frames);
  c.rows.insert(c.rows.end(), data, data + static_cast<size_t>(frames) * c.dims);
}

Corpus synthetic_corpus(uint64_t seed) {
  // 1500 clips of 40-120 frames; clip = constant style s, phase advancing.
  constexpr size_t kDims = 144, kHarmonics = 3;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> unit(0, 1);
  std::vector<double> a0(kDims * kHarmonics), a1(kDims * kHarmonics), phase(kDims * kHarmonics), slope(kDims);
  for (size_t i = 0; i < a0.size(); ++i) {
    a0[i] = normal(rng) / static_cast<double>(1 + i % kHarmonics);
    a1[i] = 0.5 * normal(rng);
    phase[i] = 2 * M_PI * unit(rng);
  }
  for (double& s : slope) s = normal(rng);
  Corpus c;
  c.dims = kDims;
  std::vector<float> clip;
  for (int id = 0; id < 1500; ++id) {
    const uint32_t frames = 40 + static_cast<uint32_t>(unit(rng) * 80);
    const double style = unit(rng), speed = 0.15 + 0.1 * unit(rng), start = 2 * M_PI * unit(rng);
    clip.assign(static_cast<size_t>(frames) * kDims, 0);
    for (uint32_t t = 0; t < frames; ++t) {
      const double phi = start + speed * t;
      for (size_t j = 0; j < kDims; ++j) {
        double v = slope[j] * style + 0.02 * normal(rng);
        for (size_t h = 0; h < kHarmonics; ++h) {
          size_t p = j * kHarmonics + h;
          v += (a0[p] + a1[p] * style) * std::sin(static_cast<double>(h + 1) * phi + phase[p]);
        }
        clip[t * kDims + j] = static_cast<float>(v);
      }
    }
    add_clip(c, clip.data(), frames);
  }
  return c;
}

Result<Corpus> real_corpus(double fps) {
  const char* env = std::getenv("MOCAPDB_DATA");
  fs::path root = fs::path(env && *env ? env : "/work/shared/data") / "bandai";
  std::vector<fs::path> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file() && io::is_motion_file(it->path())) files.push_back(it->path());
  if (files.empty()) return Status::NotFound("no Bandai clips under " + root.string());
  std::sort(files.begin(), files.end());
  Corpus c;
  c.dims = features::kFeatureDim;
  features::FeatureOptions options;
  options.fps = fps;
  size_t failed = 0;
  for (const fs::path& file : files) {
    auto motion = io::read_motion_file(file);
    if (!motion.ok()) { ++failed; continue; }
    auto mapping = skeleton::map_to_canonical(*motion, file.string());
    if (!mapping.ok()) { ++failed; continue; }
    auto feats = features::compute_features(*motion, *mapping, options);
    if (!feats.ok() || feats->frames == 0) { ++failed; continue; }
    add_clip(c, feats->values.data(), feats->frames);
  }
  std::fprintf(stderr, "real corpus: %zu clips read, %zu failed\n", c.frames_per_clip.size(), failed);
  features::FeatureStats stats = features::fit_feature_stats(c.rows.data(), c.rows.size() / c.dims, options);
  features::standardize(stats, c.rows.data(), c.rows.size() / c.dims);
  return c;
}

std::vector<float> gather(const Corpus& c, const std::vector<FrameRef>& refs) {
  std::vector<float> out;
  out.reserve(refs.size() * c.dims);
  for (const FrameRef& r : refs) {
    const float* row = c.rows.data() + (c.first_row[r.clip] + r.frame) * c.dims;
    out.insert(out.end(), row, row + c.dims);
  }
  return out;
}

void write_file(const std::string& path, const void* data, size_t bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(static_cast<const char*>(data), static_cast<std::streamsize>(bytes));
}

double exactness_error(const IsomapModel& model, const std::vector<float>& extended) {
  auto e = model.training_embedding();
  double rms = 0, worst = 0;
  const size_t d = model.dims();
  for (float v : e) rms += static_cast<double>(v) * v;
  rms = std::sqrt(rms / static_cast<double>(model.n()));
  for (size_t i = 0; i < model.n(); ++i) {
    double err = 0;
    for (size_t c = 0; c < d; ++c) err += std::pow(static_cast<double>(extended[i * d + c]) - e[i * d + c], 2);
    worst = std::max(worst, std::sqrt(err));
  }
  return worst / rms;
}

int run_size(const Config& cfg, const Corpus& corpus, size_t n, std::FILE* json, bool first) {
  auto train_refs = sample_frames(corpus.frames_per_clip, n, cfg.seed);
  auto query_refs = sample_frames(corpus.frames_per_clip, cfg.queries, cfg.seed + 1);
  if (!train_refs.ok() || !query_refs.ok()) {
    std::fprintf(stderr, "sampling failed: %s\n", (train_refs.ok() ? query_refs.status() : train_refs.status()).ToString().c_str());
    return 1;
  }
  std::vector<float> train = gather(corpus, *train_refs), queries = gather(corpus, *query_refs);
  IsomapParams params{cfg.k, cfg.dims, cfg.threads};
  IsomapTrainInfo info;
  double t0 = now(), c0 = cpu_now();
  auto model = IsomapModel::train(train.data(), n, corpus.dims, params, &info);
  double train_s = now() - t0, train_cpu = cpu_now() - c0;
  if (!model.ok()) {
    std::fprintf(stderr, "train n=%zu: %s\n", n, model.status().ToString().c_str());
    return 1;
  }
  std::vector<float> out(cfg.queries * model->dims()), residual(cfg.queries), self(model->n() * model->dims());
  t0 = now();
  c0 = cpu_now();
  Status s = model->extend(queries.data(), cfg.queries, out.data(), residual.data());
  double extend_s = now() - t0, extend_cpu = cpu_now() - c0;
  if (!s.ok() || !model->extend(model->training().data(), model->n(), self.data()).ok()) return 1;
  std::vector<float> sorted_residual = residual;
  std::sort(sorted_residual.begin(), sorted_residual.end());

  t0 = now();
  auto pca = PcaModel::train(train.data(), n, corpus.dims, cfg.dims);
  double pca_train_s = now() - t0;
  std::vector<float> pca_out(cfg.queries * static_cast<size_t>(cfg.dims));
  t0 = now();
  if (!pca.ok() || !pca->extend(queries.data(), cfg.queries, pca_out.data()).ok()) return 1;
  double pca_extend_s = now() - t0;

  std::printf("# n=%zu: %zu undirected edges, %zu eigensolver products\n", n, info.edges, info.mds_matvecs);
  std::printf("%6zu %6zu %5zu %4zu | %7.3f %7.3f %7.3f %8.3f %8.3f | %10.0f %10.0f | %9.2e | %5.2f %5.2f | %7.4f %10.0f\n", n,
              model->n(), info.components, info.exact_scans, info.seconds_knn, info.seconds_geodesic,
              info.seconds_mds, train_s, train_cpu, cfg.queries / extend_s, cfg.queries / extend_cpu,
              exactness_error(*model, self),
              sorted_residual[cfg.queries / 2], sorted_residual[cfg.queries * 99 / 100], pca_train_s,
              cfg.queries / pca_extend_s);
  std::fflush(stdout);
  if (!cfg.out.empty()) {
    std::string base = cfg.out + "/embed_n" + std::to_string(n);
    write_file(base + "_train.f32", model->training().data(), model->training().size() * sizeof(float));
    write_file(base + "_query.f32", queries.data(), queries.size() * sizeof(float));
    write_file(base + "_ours_train.f32", model->training_embedding().data(), model->training_embedding().size() * sizeof(float));
    write_file(base + "_ours_query.f32", out.data(), out.size() * sizeof(float));
    std::fprintf(json, "%s\n  {\"n\": %zu, \"rows\": %zu, \"dims_in\": %zu, \"queries\": %zu, \"prefix\": \"%s\", "
                 "\"train_s\": %.6f, \"extend_s\": %.6f, \"train_cpu\": %.6f, \"extend_cpu\": %.6f, "
                 "\"components\": %zu}",
                 first ? "" : ",", n, model->n(), corpus.dims, cfg.queries, base.c_str(), train_s, extend_s,
                 train_cpu, extend_cpu, info.components);
  }
  return 0;
}

bool parse(int argc, char** argv, Config& cfg) {
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (i + 1 >= argc) return false;
    std::string v = argv[++i];
    if (a == "--source") cfg.source = v;
    else if (a == "--k") cfg.k = std::atoi(v.c_str());
    else if (a == "--dims") cfg.dims = std::atoi(v.c_str());
    else if (a == "--threads") cfg.threads = std::atoi(v.c_str());
    else if (a == "--queries") cfg.queries = std::strtoull(v.c_str(), nullptr, 10);
    else if (a == "--fps") cfg.fps = std::atof(v.c_str());
    else if (a == "--seed") cfg.seed = std::strtoull(v.c_str(), nullptr, 10);
    else if (a == "--out") cfg.out = v;
    else if (a == "--sizes") {
      cfg.sizes.clear();
      for (size_t p = 0; p < v.size();) {
        size_t q = v.find(',', p);
        cfg.sizes.push_back(std::strtoull(v.substr(p, q - p).c_str(), nullptr, 10));
        p = q == std::string::npos ? v.size() : q + 1;
      }
    } else return false;
  }
  return cfg.queries > 0 && !cfg.sizes.empty();
}

}  // namespace
}  // namespace mocapdb::embed

int main(int argc, char** argv) {
  using namespace mocapdb::embed;
  Config cfg;
  if (!parse(argc, argv, cfg)) {
    std::fprintf(stderr, "usage: bench_embed [--source real|synthetic] [--sizes a,b,c] [--k K] [--dims D] "
                         "[--threads T] [--queries Q] [--fps F] [--seed S] [--out DIR]\n");
    return 2;
  }
  Corpus corpus;
  if (cfg.source == "synthetic") {
    corpus = synthetic_corpus(cfg.seed);
  } else {
    auto real = real_corpus(cfg.fps);
    if (!real.ok()) {
      std::fprintf(stderr, "%s\n", real.status().ToString().c_str());
      return 1;
    }
    corpus = std::move(real).value();
  }
  std::printf("bench_embed: source=%s clips=%zu frames=%zu dims=%zu k=%d d=%d threads=%d queries=%zu seed=%llu\n",
              cfg.source.c_str(), corpus.frames_per_clip.size(), corpus.rows.size() / corpus.dims, corpus.dims,
              cfg.k, cfg.dims, cfg.threads, cfg.queries, static_cast<unsigned long long>(cfg.seed));
  std::printf("     n distinct  comp scan |  knn(s)  geo(s)  mds(s) train(s)  cpu(s) | ext f/s  f/cpu-s | exact err |"
              " res50 res99 | pca(s) pca f/s\n");
  std::FILE* json = nullptr;
  if (!cfg.out.empty()) {
    std::filesystem::create_directories(cfg.out);
    json = std::fopen((cfg.out + "/embed_bench.json").c_str(), "w");
    std::fprintf(json, "{\"k\": %d, \"dims\": %d, \"threads\": %d, \"source\": \"%s\", \"runs\": [", cfg.k, cfg.dims,
                 cfg.threads, cfg.source.c_str());
  }
  int rc = 0;
  for (size_t i = 0; i < cfg.sizes.size() && rc == 0; ++i) rc = run_size(cfg, corpus, cfg.sizes[i], json, i == 0);
  if (json) {
    std::fprintf(json, "\n]}\n");
    std::fclose(json);
  }
  return rc;
}
