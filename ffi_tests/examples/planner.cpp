// Example planner loop over the tpcn C++ wrapper (include/tpcn.hpp).
//
// usage: planner MODEL.tpcn LOG.csv
//
// Reads an Argoverse 1 CSV log (TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME), replays it at 10 Hz and, at every
// step once 2 s of history exist, builds the scene of the last 20 frames (the AGENT track is the target, every
// other track an agent), calls the engine and prints the target's best forecast (lowest predicted displacement)
// with its probability (0 for a model without mode scores) and the latency of the call. Frames follow the AGENT's
// timestamps; a row within 1 ms of one of them is snapped to it, as `tpcn-tools import av1` does, so the first
// step's scene is the imported scene of the file.
//
// The engine lives in static storage and the model blob in one buffer loaded at start: the loop itself allocates
// nothing in the wrapper or the library (this example's CSV parsing uses the standard library freely).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "tpcn.hpp"

namespace {

constexpr double kSnapS = 1e-3;
constexpr int kHistory = TPCN_HISTORY;

struct Row {
    double ts;
    std::size_t track;
    double x, y;
};

struct Log {
    std::vector<double> stamps;                   // the AGENT's timestamps, sorted: frame f is stamps[f]
    std::size_t agent = 0;                        // track id of the AGENT
    std::size_t tracks = 0;                       // track ids are 0.. in order of first appearance
    std::vector<std::vector<bool>> seen;          // [track][frame]
    std::vector<std::vector<tpcn::point>> where;  // [track][frame]
};

bool read_log(const char *path, Log &log) {
    std::ifstream in(path);
    std::string line;
    if (!std::getline(in, line)) return false;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line != "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME") return false;
    std::map<std::string, std::size_t> ids;
    std::vector<Row> rows;
    bool have_agent = false;
    while (std::getline(in, line)) {
        std::stringstream ss(line);
        std::string f[6];
        for (auto &field : f) std::getline(ss, field, ',');
        auto it = ids.emplace(f[1], ids.size()).first;
        if (f[2] == "AGENT") {
            log.agent = it->second;
            have_agent = true;
        }
        rows.push_back({std::stod(f[0]), it->second, std::stod(f[3]), std::stod(f[4])});
    }
    if (!have_agent) return false;
    for (const Row &r : rows)
        if (r.track == log.agent) log.stamps.push_back(r.ts);
    std::sort(log.stamps.begin(), log.stamps.end());
    log.stamps.erase(std::unique(log.stamps.begin(), log.stamps.end()), log.stamps.end());
    log.tracks = ids.size();
    std::size_t frames = log.stamps.size();
    log.seen.assign(log.tracks, std::vector<bool>(frames, false));
    log.where.assign(log.tracks, std::vector<tpcn::point>(frames, tpcn::point{0.0, 0.0}));
    for (const Row &r : rows) {
        // nearest AGENT timestamp (the earlier one on a tie, as the importer does), within kSnapS
        std::size_t k = static_cast<std::size_t>(std::lower_bound(log.stamps.begin(), log.stamps.end(), r.ts) -
                                                  log.stamps.begin());
        double above = k < frames ? log.stamps[k] - r.ts : INFINITY;
        double below = k > 0 ? r.ts - log.stamps[k - 1] : INFINITY;
        std::size_t frame = above < below || k == 0 ? k : k - 1;
        double best = std::min(above, below);
        if (!(best <= kSnapS) || log.seen[r.track][frame]) continue;
        log.seen[r.track][frame] = true;
        log.where[r.track][frame] = {r.x, r.y};
    }
    return true;
}

}  // namespace

static tpcn::storage g_engine_memory;

int main(int argc, char **argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: %s MODEL.tpcn LOG.csv\n", argv[0]);
        return 2;
    }
    std::ifstream mf(argv[1], std::ios::binary);
    std::vector<unsigned char> model((std::istreambuf_iterator<char>(mf)), std::istreambuf_iterator<char>());
    Log log;
    if (model.empty() || !read_log(argv[2], log)) {
        std::fprintf(stderr, "cannot read %s or %s\n", argv[1], argv[2]);
        return 2;
    }
    auto created = tpcn::engine::create(g_engine_memory, model.data(), model.size());
    if (!created) {
        std::fprintf(stderr, "engine: %s\n", created.message());
        return 1;
    }
    tpcn::engine engine = std::move(created).value();

    double xs[kHistory], ys[kHistory];
    std::int32_t fs[kHistory];
    double total_us = 0.0, max_us = 0.0;
    int steps = 0;
    for (std::size_t now = kHistory - 1; now < log.stamps.size(); now++) {
        const std::size_t first = now + 1 - kHistory;
        engine.clear().value();
        for (std::size_t t = 0; t < log.tracks; t++) {
            std::size_t n = 0;
            for (std::size_t f = first; f <= now; f++) {
                if (!log.seen[t][f]) continue;
                xs[n] = log.where[t][f].x;
                ys[n] = log.where[t][f].y;
                fs[n] = static_cast<std::int32_t>(f - first);
                n++;
            }
            if (n == 0) continue;
            auto k = t == log.agent ? tpcn::kind::target : tpcn::kind::agent;
            auto added = engine.add(k, static_cast<std::int64_t>(t), xs, ys, fs, n);
            if (!added) {
                std::fprintf(stderr, "frame %zu track %zu: %s\n", now, t, added.message());
                return 1;
            }
        }
        auto t0 = std::chrono::steady_clock::now();
        auto p = engine.predict();
        auto t1 = std::chrono::steady_clock::now();
        double us = std::chrono::duration<double, std::micro>(t1 - t0).count();
        if (!p) {
            std::fprintf(stderr, "frame %zu: %s (%s)\n", now, p.message(), engine.last_error().message);
            return 1;
        }
        tpcn::agent target = p->target();
        tpcn::point end = target.at(0, target.horizon() - 1);
        std::printf("step %zu t=%.3f agents=%zu target=%lld best_end=%.17g %.17g disp=%.4f prob=%.4f "
                    "latency_us=%.0f\n",
                    now, log.stamps[now] - log.stamps[0], p->size(), static_cast<long long>(target.track()), end.x,
                    end.y, static_cast<double>(target.disp()[0]), static_cast<double>(target.prob()[0]), us);
        total_us += us;
        max_us = std::max(max_us, us);
        steps++;
    }
    std::printf("summary steps=%d mean_latency_us=%.0f max_latency_us=%.0f\n", steps, steps ? total_us / steps : 0.0,
                max_us);
    return 0;
}
