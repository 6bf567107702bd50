/* pmd.h: the C API of the pmd SDK (libpmd_sdk_c), for C, C#, LabVIEW's
 * Call Library Function node, Python ctypes and anything with a C FFI.
 *
 *   pmd_client* c = NULL;
 *   if (pmd_connect("unix:/var/lib/pmdd/pmdd.sock", NULL, NULL, "operator", &c) != PMD_OK) {
 *     fprintf(stderr, "%s\n", pmd_last_error_message());
 *     return 1;
 *   }
 *   int64_t id = 0;
 *   pmd_start(c, "W1", "", 0, PMD_KIND_UNSPECIFIED, "", &id);
 *   pmd_measurement m;
 *   pmd_wait(c, id, 600000, &m);
 *   pmd_close(c);
 *
 * Conventions:
 *  - Every function but pmd_close, pmd_version and pmd_strerror returns a
 *    pmd_code (PMD_OK is 0). On failure the calling thread's last error
 *    (pmd_last_error, pmd_last_error_message) says why: the gRPC code and,
 *    when pmdd sent one, the fault of docs/errors.md with its field, reason
 *    and action. No C++ exception crosses this API.
 *  - Handles are opaque; pmd_close(NULL) is harmless. One pmd_client may be
 *    used from several threads.
 *  - Strings in are UTF-8, NUL-terminated; NULL means empty; one that is
 *    not UTF-8 is PMD_E_INVALID_ARGUMENT naming the parameter, and nothing
 *    is sent. Strings out
 *    are fixed-size char arrays in the structs, NUL-terminated, truncated
 *    when longer (so the structs are plain memory for every FFI).
 *  - Numbers a measurement did not produce are NaN (the has_* flags say so
 *    too).
 *  - This library is built on the C++ one (libpmd_sdk) and shares its
 *    libpmd_protocol: a process may use both, or load plug-ins built on
 *    either (pmd.v1's protobuf descriptors are registered once).
 */
#ifndef PMD_PMD_H
#define PMD_PMD_H

#include <stddef.h>
#include <stdint.h>

#if defined(_WIN32)
#if defined(PMD_SDK_C_BUILD)
#define PMD_EXPORT __declspec(dllexport)
#else
#define PMD_EXPORT __declspec(dllimport)
#endif
#else
#define PMD_EXPORT __attribute__((visibility("default")))
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* The SDK's version; pmd_version() returns the library's own, which a
 * program compares with the header it was built with. */
#define PMD_SDK_VERSION_MAJOR 0
#define PMD_SDK_VERSION_MINOR 1
#define PMD_SDK_VERSION_PATCH 0
#define PMD_SDK_VERSION "0.1.0"
PMD_EXPORT const char* pmd_version(void);

/* Return codes. Numbers are stable: new ones are only added. */
typedef enum pmd_code {
  PMD_OK = 0,
  PMD_E_INVALID_ARGUMENT = 1, /* a bad argument (this API's, or a request field pmdd refused) */
  PMD_E_CONNECT = 2,          /* pmdd cannot be reached (not running, socket permission, network) */
  PMD_E_UNAUTHENTICATED = 3,  /* no token, or not one of pmdd's */
  PMD_E_PERMISSION = 4,       /* the token's role is below the call's */
  PMD_E_NOT_FOUND = 5,        /* no such measurement, recipe or map */
  PMD_E_REFUSED = 6,          /* the tool's state or setup refuses it (busy, interlock, no pre, ...) */
  PMD_E_HARDWARE = 7,         /* a 2xx hardware fault (UNAVAILABLE with a fault) */
  PMD_E_TIMEOUT = 8,          /* the deadline passed */
  PMD_E_BUFFER_TOO_SMALL = 9, /* the caller's buffer is smaller than the answer: query the size first */
  PMD_E_UNIMPLEMENTED = 10,   /* this pmdd does not serve the call */
  PMD_E_DATA = 11,            /* a transfer failed its CRC32C, or stored data are corrupt */
  PMD_E_CANCELLED = 12,
  PMD_E_MEASUREMENT_FAILED = 13, /* pmd_wait: the measurement ended failed or aborted (see its error_*) */
  PMD_E_INTERNAL = 14            /* anything else (a bug, out of memory): the message says what */
} pmd_code;

/* "ok", "cannot connect", ...: a constant string for a code. */
PMD_EXPORT const char* pmd_strerror(int code);

typedef struct pmd_error {
  int code;            /* pmd_code */
  int grpc_code;       /* grpc::StatusCode (0 .. 16); 0 for errors of this API */
  uint32_t fault_code; /* docs/errors.md (401, 405, ...); 0: none */
  char fault_name[64]; /* "recipe_invalid" */
  char field[256];     /* "wafer_id", "recipe.fringes.steps", "map" */
  char reason[1024];   /* why, for a person */
  char action[512];    /* what the operator does about it */
  char message[2048];  /* one line with all of it */
} pmd_error;

/* The calling thread's last error (code PMD_OK when the last call worked). */
PMD_EXPORT int pmd_last_error(pmd_error* out);
/* The same line as pmd_error.message; valid until this thread's next call. */
PMD_EXPORT const char* pmd_last_error_message(void);

typedef struct pmd_client pmd_client;

/* Connects and calls GetInfo. target: "unix:/var/lib/pmdd/pmdd.sock" or
 * "127.0.0.1:50051" (NULL: $PMDD_SOCKET, else the default socket). token:
 * the bearer token, or NULL to read tokens_file (NULL: the tokens file
 * beside the socket); role: "viewer" .. "admin" (NULL: the highest). */
PMD_EXPORT int pmd_connect(const char* target, const char* token, const char* tokens_file, const char* role,
                           pmd_client** out);
/* pmd_connect over TLS, to a TCP listener that has it (docs/api.md "TLS").
 * One of: tls_cert_file, a PEM file whose certificates alone are trusted
 * (the tool's <state-dir>/tls/cert.pem copied from it); tls_fingerprint,
 * the SHA-256 of the tool's certificate as pmdd logs it ("SHA256:AB:CD:..."),
 * which alone is accepted. The other NULL. tls_server_name: the name the
 * certificate file's certificate must carry (NULL: "pmdd", what pmdd's own
 * certificate carries). Both NULL: as pmd_connect. */
PMD_EXPORT int pmd_connect_tls(const char* target, const char* token, const char* tokens_file, const char* role,
                               const char* tls_cert_file, const char* tls_fingerprint, const char* tls_server_name,
                               pmd_client** out);
PMD_EXPORT void pmd_close(pmd_client* client);

typedef struct pmd_info {
  char product[32];
  char daemon_version[64];
  char build_revision[64];
  uint32_t api_major, api_minor;
  char tool_id[128];
  char hostname[128];
  int simulated;
  char active_calibration_id[80];
} pmd_info;
PMD_EXPORT int pmd_get_info(pmd_client* client, pmd_info* out);
/* Just the daemon's version string into buf (capacity bytes with the NUL). */
PMD_EXPORT int pmd_daemon_version(pmd_client* client, char* buf, size_t capacity);

/* pmd.v1.ToolState numbers. */
enum {
  PMD_STATE_UNSPECIFIED = 0, PMD_STATE_IDLE = 1, PMD_STATE_READY = 2, PMD_STATE_LOADING = 3, PMD_STATE_CAPTURING = 4,
  PMD_STATE_PROCESSING = 5, PMD_STATE_DONE = 6, PMD_STATE_ERROR = 7, PMD_STATE_ABORTING = 8
};

typedef struct pmd_tool_status {
  int state;        /* PMD_STATE_* */
  char state_name[32];
  int64_t current_measurement_id;
  double progress_percent;
  char step[128];
  uint32_t last_error_code;
  char last_error_name[64];
  char last_error_reason[1024];
  uint64_t results_since_start;
  int64_t last_result_id;
} pmd_tool_status;
PMD_EXPORT int pmd_get_status(pmd_client* client, pmd_tool_status* out);

/* pmd.v1.MeasurementKind numbers; UNSPECIFIED: the recipe's. */
enum { PMD_KIND_UNSPECIFIED = 0, PMD_KIND_SINGLE = 1, PMD_KIND_PRE = 2, PMD_KIND_POST = 3 };
/* pmd.v1.MeasurementState numbers. */
enum { PMD_MEAS_RUNNING = 1, PMD_MEAS_DONE = 2, PMD_MEAS_FAILED = 3, PMD_MEAS_ABORTED = 4, PMD_MEAS_PURGED = 5 };

/* Starts a measurement; *id_out is its id once accepted. recipe NULL or
 * "": the simulated wafer's built-in recipe. */
PMD_EXPORT int pmd_start(pmd_client* client, const char* wafer_id, const char* lot, uint32_t slot, int kind,
                         const char* recipe, int64_t* id_out);

/* Processes stored measurement `id`'s raw frames again into a new
 * measurement (its recipe kept them); *id_out is the new id. recipe NULL
 * or "": the one it ran with; recipe_version 0: the latest. */
PMD_EXPORT int pmd_reprocess(pmd_client* client, int64_t id, const char* recipe, uint32_t recipe_version, int64_t* id_out);

typedef struct pmd_measurement {
  int64_t id;
  char wafer_id[40];
  char lot[24];
  uint32_t slot;
  int kind;  /* PMD_KIND_* */
  char recipe_name[72];
  uint32_t recipe_version;
  int state; /* PMD_MEAS_* */
  char state_name[16];
  uint32_t error_code;
  char error_name[64];
  char error_message[1024];
  int64_t started_unix_ms, finished_unix_ms;
  int has_stress, has_shape;
  double stress_mean_mpa, stress_x_center_mpa, stress_y_center_mpa; /* NaN unless has_stress */
  double bow_um, warp_um, radius_m;                                 /* NaN unless has_shape */
  int judgement;  /* 0 not judged, 1 none, 2 pass, 3 fail */
  int64_t pre_id; /* 0: none */
} pmd_measurement;

/* Waits until measurement id ends (at most timeout_ms; <= 0: 10 min) and
 * fills *out (may be NULL). PMD_E_MEASUREMENT_FAILED when it ended failed
 * or aborted: *out and the last error carry its fault. */
PMD_EXPORT int pmd_wait(pmd_client* client, int64_t id, int32_t timeout_ms, pmd_measurement* out);
PMD_EXPORT int pmd_get_measurement(pmd_client* client, int64_t id, pmd_measurement* out);
PMD_EXPORT int pmd_abort(pmd_client* client, int64_t id);
PMD_EXPORT int pmd_reset_error(pmd_client* client);

typedef struct pmd_map_grid {
  double x0_mm, y0_mm, dx_mm, dy_mm;
  uint32_t nx, ny;
  char unit[16];
} pmd_map_grid;

/* The grid of map `name` of measurement id (from its summary), without
 * fetching it: values = nx * ny floats. */
PMD_EXPORT int pmd_map_grid_of(pmd_client* client, int64_t id, const char* name, pmd_map_grid* grid);
typedef struct pmd_map_info {
  char name[64];        /* "height", "stress_x", ... */
  pmd_map_grid grid;    /* with its unit */
  uint64_t tiff_bytes;  /* the stored TIFF's size (pmd_fetch_map_tiff's buffer) */
} pmd_map_info;
/* Every map of measurement id (its summary's, then its stress and study
 * maps), into out[0 .. capacity); *count_out is how many there are: more
 * than capacity is PMD_E_BUFFER_TOO_SMALL with the first capacity written. */
PMD_EXPORT int pmd_list_maps(pmd_client* client, int64_t id, pmd_map_info* out, size_t capacity, size_t* count_out);
/* Fetches map `name` as float32 values (row j = 0, the smallest y, first;
 * NaN: no data) into values[0 .. capacity). *count_out (may be NULL) is
 * nx * ny. values NULL or capacity too small: PMD_E_BUFFER_TOO_SMALL with
 * *count_out and *grid (may be NULL) set, nothing transferred. */
PMD_EXPORT int pmd_fetch_map(pmd_client* client, int64_t id, const char* name, float* values, size_t capacity,
                             size_t* count_out, pmd_map_grid* grid);
/* The stored float32 TIFF of the map, byte for byte; as pmd_fetch_map for
 * the buffer (*size_out is its size). */
PMD_EXPORT int pmd_fetch_map_tiff(pmd_client* client, int64_t id, const char* name, unsigned char* buf, size_t capacity,
                                  size_t* size_out);

/* Stores a new version of the recipe in `json` (engineer); *version_out
 * (may be NULL) is the version stored, or the latest when the text was
 * unchanged. */
PMD_EXPORT int pmd_recipe_put(pmd_client* client, const char* json, uint32_t* version_out);

/* The reference sphere of a verification (docs/calibration.md step 5) and
 * its tolerances. Zero-initialise it, then set radius_mm (> 0 concave,
 * < 0 convex) and aperture_mm; every other 0 takes pmdd's default
 * (tolerances 0.1 %, 0.48 um, 0.045 um; the recipe's grid and edge
 * exclusion). */
typedef struct pmd_sphere {
  double radius_mm, aperture_mm, nominal_z_mm;
  double grid_mm, edge_exclusion_mm;
  double max_radius_error_pct, max_pv_um, max_rms_um;
} pmd_sphere;

typedef struct pmd_verification {
  int passed;
  char calibration_id[80];
  int64_t measurement_id;  /* the stored measurement: its maps, sphere_residual among them */
  double nominal_radius_mm, measured_radius_mm, radius_error_pct;
  double residual_pv_um, residual_rms_um;
  uint64_t nodes;
  char exceeded[96];       /* the exceeded tolerances' names, comma-separated ("max_pv_um"); "" when passed */
  int64_t time_unix_ms;
} pmd_verification;

/* Measures the reference sphere on the pins with a calibration
 * (calibration_id NULL or "": the active one) and judges it (engineer).
 * A whole measurement: waits up to timeout_ms (<= 0: 15 min), after which
 * pmdd aborts it. PMD_OK whenever the measurement worked, also when the
 * calibration did not pass (out->passed 0); a sphere out of range is
 * PMD_E_INVALID_ARGUMENT with fault 410 naming the field. */
PMD_EXPORT int pmd_calibration_verify(pmd_client* client, const char* calibration_id, const pmd_sphere* sphere,
                                      int32_t timeout_ms, pmd_verification* out);

/* What a calibration fit on the tool gave (Calibration.Fit). */
typedef struct pmd_fit_result {
  char calibration_id[80];  /* stored, not active: an admin activates it */
  int created;              /* 0: the same file was stored before */
  uint32_t views;
  double screen_translation_mm[3];      /* the screen's pose in the camera frame */
  double screen_translation_std_mm[3];  /* 1-sigma */
  double screen_rotation_std_deg[3];
  double worst_residual_rms_px;         /* over the views, in screen pixels */
  double sag_pv_mm, seconds;
} pmd_fit_result;

/* Fits the screen from `count` mirror poses the tool captured (the ids of
 * done measurements of a capture-only recipe, at least 3) and stores the
 * calibration, not active (engineer; docs/calibration.md "On the tool").
 * camera_json NULL or "": the active calibration's camera, else a
 * camera.json's text; label NULL: none; stride_px 0: 2; no_sag non-zero:
 * no screen sag. Waits up to timeout_ms (<= 0: 5 min). A view that cannot
 * be used is PMD_E_INVALID_ARGUMENT with fault 412 naming it
 * ("view_ids[2]"); a fit that fails, fault 308. Nothing is stored then. */
PMD_EXPORT int pmd_calibration_fit(pmd_client* client, const int64_t* view_ids, size_t count, const char* camera_json,
                                   const char* label, uint32_t stride_px, int no_sag, int32_t timeout_ms, pmd_fit_result* out);

/* What a camera fit on the tool gave (Calibration.Fit, FIT_KIND_CAMERA). */
typedef struct pmd_camera_fit_result {
  uint32_t views;
  uint32_t corners_found;                /* views in which the board was found */
  double fx, fy, cx, cy;                 /* px; 0 when only checked */
  double fx_std, fy_std, cx_std, cy_std; /* 1-sigma */
  double rms_px;                         /* reprojection RMS over every corner */
  double worst_coverage;                 /* the smallest fraction of the image a view's corners span */
} pmd_camera_fit_result;

/* Fits the camera's intrinsics from `count` board views the tool captured
 * (capture-only measurements, at least 3; with check_only non-zero, at
 * least 1 and nothing is fitted: only each view's board is found) of a
 * checkerboard of cols x rows inner corners, square_mm squares (engineer;
 * docs/calibration.md "On the tool"). camera.json is written to
 * camera_json (capacity bytes; *size_out the bytes it needs, without the
 * terminating NUL; PMD_E_BUFFER_TOO_SMALL when it does not fit); nothing
 * is stored on the tool. Waits up to timeout_ms (<= 0: 5 min). */
PMD_EXPORT int pmd_calibration_fit_camera(pmd_client* client, const int64_t* view_ids, size_t count, uint32_t cols, uint32_t rows,
                                          double square_mm, int check_only, int32_t timeout_ms, pmd_camera_fit_result* out,
                                          char* camera_json, size_t capacity, size_t* size_out);

/* ---- Starting with a request id ---------------------------------------- */

/* As pmd_start, with the recipe's version (0: the latest) and a request id
 * (NULL or "": none; 1 .. 64 printable ASCII): a start sent again with the
 * same request id (after a lost answer) returns the measurement the first
 * one started instead of starting another, so a retry is harmless. */
PMD_EXPORT int pmd_start_request(pmd_client* client, const char* wafer_id, const char* lot, uint32_t slot, int kind,
                                 const char* recipe, uint32_t recipe_version, const char* request_id, int64_t* id_out);

/* ---- Listing and querying results -------------------------------------- */

/* Every field optional: NULL strings and zeros match anything. Zero-
 * initialise it, then set what to match. */
typedef struct pmd_measurement_filter {
  const char* wafer_id;
  const char* lot;
  const char* recipe_name;
  int state;                    /* PMD_MEAS_*; 0: any */
  int kind;                     /* PMD_KIND_*; 0: any */
  int64_t started_from_unix_ms; /* 0: no lower bound */
  int64_t started_to_unix_ms;   /* 0: no upper bound (exclusive) */
} pmd_measurement_filter;

/* The stored measurements that match `filter` (NULL: all), newest first,
 * at most `capacity` of them into out[0 .. capacity); *count_out is the
 * number written. To page back in time, list again with
 * started_to_unix_ms = the last one's started_unix_ms. */
PMD_EXPORT int pmd_list_measurements(pmd_client* client, const pmd_measurement_filter* filter, pmd_measurement* out,
                                     size_t capacity, size_t* count_out);

/* Measurement id's summary.json (docs/dataset-format.md) as text into
 * buf[0 .. capacity), NUL-terminated; *size_out (may be NULL) is its
 * length without the NUL. buf NULL or capacity <= length:
 * PMD_E_BUFFER_TOO_SMALL with *size_out set. The same rule holds for every
 * text out of a buffer below (pmd_recipe_get, pmd_config_get). */
PMD_EXPORT int pmd_get_summary_json(pmd_client* client, int64_t id, char* buf, size_t capacity, size_t* size_out);

/* ---- Recipes ------------------------------------------------------------ */

typedef struct pmd_recipe_summary {
  char name[72];
  uint32_t version;  /* the latest */
  char description[1032];
  int kind;          /* PMD_KIND_*: the recipe's default */
  double wafer_diameter_mm;
  int64_t created_unix_ms;
} pmd_recipe_summary;

/* The stored recipes (their latest versions), by name, into
 * out[0 .. capacity); *count_out is how many there are: more than
 * capacity is PMD_E_BUFFER_TOO_SMALL with the first capacity written. */
PMD_EXPORT int pmd_recipe_list(pmd_client* client, pmd_recipe_summary* out, size_t capacity, size_t* count_out);
/* Recipe `name` at `version` (0: the latest) as its JSON text (the text
 * rule of pmd_get_summary_json); *version_out (may be NULL) is the version. */
PMD_EXPORT int pmd_recipe_get(pmd_client* client, const char* name, uint32_t version, char* buf, size_t capacity,
                              size_t* size_out, uint32_t* version_out);
/* Checks a recipe's JSON as pmd_recipe_put would, storing nothing.
 * PMD_OK when the check ran: *valid_out is 1, or 0 and the last error
 * says what is wrong (field, reason and the fault's code, as a refused put
 * would). */
PMD_EXPORT int pmd_recipe_validate(pmd_client* client, const char* json, int* valid_out);
/* Deletes recipe `name` (engineer): it can no longer be started; the
 * measurements made with it keep it. */
PMD_EXPORT int pmd_recipe_delete(pmd_client* client, const char* name);

/* ---- Calibrations ------------------------------------------------------- */

typedef struct pmd_calibration {
  char id[80];    /* the file's SHA-256 */
  char label[136];
  int64_t created_unix_ms, uploaded_unix_ms;
  char camera[136];
  char panel[136];
  uint64_t bytes;
  int active;
  int verified;              /* 1: a verification is on record */
  int verification_passed;   /* the last verification's verdict */
} pmd_calibration;

/* The stored calibrations, newest first (the rule of pmd_recipe_list). */
PMD_EXPORT int pmd_calibration_list(pmd_client* client, pmd_calibration* out, size_t capacity, size_t* count_out);
/* Uploads a calibration file's bytes (admin), activating it when
 * `activate` is nonzero; *out (may be NULL) is what pmdd stored. A file
 * pmdd refuses stores nothing (faults 304 and 305, naming the field). */
PMD_EXPORT int pmd_calibration_upload(pmd_client* client, const unsigned char* bytes, size_t size, const char* label,
                                      int activate, pmd_calibration* out);
/* Makes stored calibration `id` the active one (admin); refused while a
 * measurement runs (405). */
PMD_EXPORT int pmd_calibration_activate(pmd_client* client, const char* id, pmd_calibration* out);

/* ---- Following: callbacks ----------------------------------------------- */

/* Callbacks run on the thread that called pmd_watch or pmd_watch_events,
 * one at a time; they must not call this library with the same client
 * (another client is fine). Return 0 to go on, nonzero to stop. */
typedef int (*pmd_progress_fn)(void* user, int64_t id, double progress_percent, const char* step);

/* Follows measurement id until it ends, calling on_progress (may be NULL)
 * for each progress message, then fills *out (may be NULL) as pmd_wait
 * does, with its return codes; a callback that stops it: PMD_E_CANCELLED. */
PMD_EXPORT int pmd_watch(pmd_client* client, int64_t id, pmd_progress_fn on_progress, void* user, pmd_measurement* out);

/* pmd.v1.EventType numbers. */
enum { PMD_EVENT_STATE = 1, PMD_EVENT_PROGRESS = 2, PMD_EVENT_WARNING = 3, PMD_EVENT_RESULT = 4, PMD_EVENT_LOST = 5 };

typedef struct pmd_event {
  int type;  /* PMD_EVENT_* */
  char type_name[32];
  uint64_t sequence;
  int64_t time_unix_ms;
  int state; /* PMD_STATE_* */
  char state_name[32];
  int64_t measurement_id;
  double progress_percent;
  char step[128];
  char text[1024];
  uint32_t fault_code;  /* a RESULT's or STATE's fault; 0: none */
  char fault_name[64];
  uint64_t lost;        /* PMD_EVENT_LOST: events this stream dropped */
} pmd_event;

typedef int (*pmd_event_fn)(void* user, const pmd_event* event);

/* The tool's events as they happen, each passed to on_event, until it
 * returns nonzero (then PMD_OK) or the stream fails (PMD_E_CONNECT when
 * pmdd stops). Blocks the calling thread meanwhile. */
PMD_EXPORT int pmd_watch_events(pmd_client* client, pmd_event_fn on_event, void* user);
/* The same for the event types types[0 .. count) only (PMD_EVENT_*; count
 * 0: all). A type pmdd does not know is PMD_E_INVALID_ARGUMENT naming
 * "types". */
PMD_EXPORT int pmd_watch_events_of(pmd_client* client, const int* types, size_t count, pmd_event_fn on_event, void* user);

/* ---- What the daemon serves ------------------------------------------- */

/* *has_out is 1 when pmdd serves capability `name` ("measurements.fetch_map",
 * "measurements.reprocess", ...: the list in docs/api.md), as GetInfo said
 * at connect. */
PMD_EXPORT int pmd_has_capability(pmd_client* client, const char* name, int* has_out);

typedef struct pmd_limits {
  uint32_t max_message_bytes, max_chunk_bytes, default_chunk_bytes;
  uint32_t max_page_size, default_page_size;
  uint32_t max_recipe_bytes, max_config_bytes;
  uint64_t max_calibration_bytes;
  uint32_t max_wafer_id_length, max_lot_length, max_slot;
  uint32_t event_queue_capacity;
} pmd_limits;
/* The limits pmdd applies (GetInfo at connect). */
PMD_EXPORT int pmd_get_limits(pmd_client* client, pmd_limits* out);

/* ---- pmdd's configuration ------------------------------------------------ */

/* The config file's JSON (effective nonzero: with every default written
 * out), with the text rule of pmd_get_summary_json; revision (may be NULL)
 * receives its revision (80 bytes hold it), for pmd_config_set. Engineer. */
PMD_EXPORT int pmd_config_get(pmd_client* client, int effective, char* buf, size_t capacity, size_t* size_out, char* revision,
                              size_t revision_capacity);
/* Replaces the config file with `json` (admin), only if it still has
 * expected_revision (NULL or "": whatever it has), or only checks it when
 * validate_only is nonzero. A bad config is PMD_E_INVALID_ARGUMENT naming
 * the JSON path; while a measurement runs, a key that would apply at once
 * and affect it (the quota, the PLC's) is refused with 405 naming it. The
 * changed keys, comma-separated, into applied (in effect at once: the log's
 * levels, the quota, the PLC's allowlist, timeouts and recipe numbers) and
 * restart_required (at pmdd's next start); revision receives
 * the new revision. Each of the three may be NULL. */
PMD_EXPORT int pmd_config_set(pmd_client* client, const char* json, const char* expected_revision, int validate_only,
                              char* applied, size_t applied_capacity, char* restart_required, size_t restart_capacity,
                              char* revision, size_t revision_capacity);

/* ---- Resumable fetches --------------------------------------------------- */

/* A map's bytes fetched in checked chunks (each with its CRC32C, the whole
 * with the object's), which can stop and go on from the bytes already
 * checked: after a lost connection, or when the caller's chunk callback
 * stops it. One transfer is for one map of one measurement. */
typedef struct pmd_transfer pmd_transfer;
/* pmd.v1.MapEncoding numbers: the stored float32 TIFF, byte for byte, or
 * the values as little-endian float32 (row j = 0 first). */
enum { PMD_ENCODING_TIFF = 1, PMD_ENCODING_RAW_F32LE = 2 };

/* chunk_bytes: the chunk size asked (0: pmdd's default, 1 MiB; at most
 * 2 MiB). */
PMD_EXPORT int pmd_transfer_new(int encoding, uint32_t chunk_bytes, pmd_transfer** out);
PMD_EXPORT void pmd_transfer_free(pmd_transfer* transfer);
/* Called after each checked chunk with the bytes held and the total;
 * nonzero stops the fetch (PMD_E_CANCELLED), keeping what came. */
typedef int (*pmd_chunk_fn)(void* user, uint64_t held, uint64_t total);
/* Fetches map `name` of measurement id into `transfer`, from the bytes it
 * holds to the end (a lost stream or a bad chunk is fetched again from the
 * checked offset a few times before an error is returned); call again to
 * resume after an error. on_chunk may be NULL. */
PMD_EXPORT int pmd_fetch_map_resume(pmd_client* client, int64_t id, const char* name, pmd_transfer* transfer,
                                    pmd_chunk_fn on_chunk, void* user);
/* The transfer's state: bytes held, the total (0 until the first chunk),
 * complete (1: every byte, and the object's CRC32C matched). Any pointer
 * may be NULL. */
PMD_EXPORT int pmd_transfer_state(const pmd_transfer* transfer, uint64_t* held, uint64_t* total, int* complete);
/* The bytes held, into buf[0 .. capacity) (PMD_E_BUFFER_TOO_SMALL with
 * *size_out set when it does not fit). */
PMD_EXPORT int pmd_transfer_copy(const pmd_transfer* transfer, unsigned char* buf, size_t capacity, size_t* size_out);

/* A measurement's kept raw frames (16-bit PNG, the recipe's keep_raw_frames),
 * fetched one after the other, each checked chunk by chunk and whole, and
 * resumable from the frame and byte held. One transfer is for the frames
 * of one measurement. chunk_bytes as pmd_transfer_new's. */
typedef struct pmd_frames_transfer pmd_frames_transfer;
PMD_EXPORT int pmd_frames_transfer_new(uint32_t chunk_bytes, pmd_frames_transfer** out);
PMD_EXPORT void pmd_frames_transfer_free(pmd_frames_transfer* transfer);
/* Called with each whole, checked frame: its index among count, its name
 * ("frames/frame_000.png") and bytes, valid only during the call (copy
 * them to keep them). Nonzero stops the fetch (PMD_E_CANCELLED); the
 * transfer resumes at the next frame. */
typedef int (*pmd_frame_fn)(void* user, uint32_t index, uint32_t count, const char* name, const unsigned char* data, size_t size);
/* Fetches the frames of measurement id from where `transfer` stands to the
 * last, calling on_frame (must not be NULL) for each; a lost stream is
 * resumed from the checked offset a few times before an error is returned;
 * call again to resume after an error. PMD_E_REFUSED (fault 409) when the
 * recipe kept no frames. */
PMD_EXPORT int pmd_fetch_frames(pmd_client* client, int64_t id, pmd_frames_transfer* transfer, pmd_frame_fn on_frame, void* user);
/* The next frame due, how many there are (0 until the first chunk), and
 * complete (1: every frame was passed on). Any pointer may be NULL. */
PMD_EXPORT int pmd_frames_transfer_state(const pmd_frames_transfer* transfer, uint32_t* next_index, uint32_t* count, int* complete);

#ifdef __cplusplus
}
#endif

#endif /* PMD_PMD_H */
