//! `#[derive(Actuation)]`: a world's command type's controls, declared on its fields.
//!
//! ```ignore
//! #[derive(Debug, Clone, Copy, Default, PartialEq, Message, Actuation)]
//! #[repr(C)]
//! #[message(type_name = "acme::RoverCommand")]
//! pub struct RoverCommand {
//!     /// Common header.
//!     pub header: SampleHeader,
//!     /// Forward speed, m/s.
//!     #[control(unit = "m/s", limit = 0.5, drive)]
//!     pub speed: f64,
//!     /// Yaw rate, rad/s, positive to the left.
//!     #[control(unit = "rad/s", limit = 1.0)]
//!     pub yaw_rate: f64,
//! }
//! ```
//!
//! Every `#[control]` field is an `f64` control named as the field, with its unit and the
//! supervisor's default bound (any constant expression); exactly one is the `drive`, the
//! control that moves the vehicle forward. Fields without the attribute are carried but
//! not controls.

use proc_macro2::TokenStream as Tokens;
use quote::quote;
use syn::{Data, DeriveInput, Fields, LitStr};

/// One `#[control]` field.
struct ControlField {
    ident: syn::Ident,
    unit: String,
    limit: syn::Expr,
    drive: bool,
}

fn control_of(f: &syn::Field) -> syn::Result<Option<ControlField>> {
    let Some(attr) = f.attrs.iter().find(|a| a.path().is_ident("control")) else {
        return Ok(None);
    };
    let ident = f.ident.clone().expect("named fields");
    let (mut unit, mut limit, mut drive) = (None, None, false);
    attr.parse_nested_meta(|m| {
        if m.path.is_ident("unit") {
            unit = Some(m.value()?.parse::<LitStr>()?.value());
        } else if m.path.is_ident("limit") {
            limit = Some(m.value()?.parse::<syn::Expr>()?);
        } else if m.path.is_ident("drive") {
            drive = true;
        } else {
            return Err(m.error(
                "unknown control attribute; expected `unit = \"m/s\"`, `limit = <bound>` or `drive`",
            ));
        }
        Ok(())
    })?;
    let missing = |what: &str| syn::Error::new_spanned(attr, format!("#[control] needs `{what}`"));
    Ok(Some(ControlField {
        ident,
        unit: unit.ok_or_else(|| missing("unit = \"...\""))?,
        limit: limit.ok_or_else(|| missing("limit = <bound>"))?,
        drive,
    }))
}

/// The `Actuation` impl of `input`.
pub(crate) fn expand(input: &DeriveInput) -> syn::Result<Tokens> {
    let name = &input.ident;
    let Data::Struct(data) = &input.data else {
        return Err(syn::Error::new_spanned(name, "a command is a struct"));
    };
    let Fields::Named(named) = &data.fields else {
        return Err(syn::Error::new_spanned(name, "a command has named fields"));
    };
    let controls: Vec<ControlField> = named
        .named
        .iter()
        .filter_map(|f| control_of(f).transpose())
        .collect::<syn::Result<_>>()?;
    if controls.is_empty() {
        return Err(syn::Error::new_spanned(
            name,
            "a command needs at least one #[control(unit = ..., limit = ...)] field",
        ));
    }
    let drives: Vec<usize> = (0..controls.len()).filter(|i| controls[*i].drive).collect();
    let [drive] = drives[..] else {
        return Err(syn::Error::new_spanned(
            name,
            "exactly one control must be the `drive` (the one that moves the vehicle forward)",
        ));
    };
    let a = quote!(::reflex_runtime::actuation);
    let entries = controls.iter().map(|c| {
        let (field, unit, limit) = (c.ident.to_string(), &c.unit, &c.limit);
        quote!(#a::Control { name: #field, unit: #unit, limit: #limit })
    });
    let idents: Vec<&syn::Ident> = controls.iter().map(|c| &c.ident).collect();
    let index: Vec<usize> = (0..controls.len()).collect();
    Ok(quote! {
        impl #a::Actuation for #name {
            const CONTROLS: &'static [#a::Control] = &[#(#entries),*];
            const DRIVE: usize = #drive;
            fn get(&self, i: usize) -> f64 {
                match i {
                    #( #index => self.#idents, )*
                    _ => f64::NAN,
                }
            }
            fn set(&mut self, i: usize, value: f64) {
                match i {
                    #( #index => self.#idents = value, )*
                    _ => {}
                }
            }
        }
    })
}
