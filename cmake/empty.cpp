// libmocapdb is assembled from the module archives; this file gives the
// shared library target a translation unit of its own.
